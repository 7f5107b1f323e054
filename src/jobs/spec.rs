//! The job spec of docs/API.md, as normalised: every default filled in.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use super::schema;

/// A job spec: the gear, the uncertain parameters, the solvers, the outputs.
///
/// The schema states every rule of one field (names, ranges, lengths); the validator also checks rules that
/// join fields (a normal's mean +/- 5 std inside the parameter's domain, uniform low < high, each parameter
/// and label once, the job-size limits over the grid and the solvers), each named in a 422's `errors`.
/// Maxima that come from the service's limits are those of the serving process's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// A free-form name, at most 200 characters.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = String, required = false, max_length = 200)]
    pub name: Option<String>,
    /// The preset whose values the model starts from (`guerine2015`, also when left out).
    #[schema(schema_with = schema::preset, required = false)]
    pub preset: String,
    /// Overrides of preset values, by the API names of docs/MODEL.md, each in its parameter's domain (none when
    /// left out), and the mesh's contact model (`mesh_contact`, `backlash`).
    #[schema(schema_with = schema::model, required = false)]
    pub model: ModelSpec,
    /// The time grid (the preset's 100 mesh periods of 100 steps when left out).
    #[schema(required = false)]
    pub time: TimeSpec,
    /// The uncertain parameters, each once, with its distribution in the parameter's own units.
    #[schema(schema_with = schema::uncertain)]
    pub uncertain: Vec<UncertainSpec>,
    /// The solvers to run, each with a unique label.
    #[schema(min_items = 1)]
    pub solvers: Vec<SolverSpec>,
    /// Outputs to report, each once: coordinates, `dte`, `mesh_force`; reported in the order of Q, then `dte`
    /// and `mesh_force` (the eight coordinates when left out; none in a sweep, which refuses them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(schema_with = schema::outputs, required = false)]
    pub outputs: Vec<String>,
    /// Quantities of interest, one number per run, whose distributions every solver reports (none when left
    /// out); labels are unique.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(required = false, max_items = 64)]
    pub quantities: Vec<QuantitySpec>,
    /// Probabilities of the quantiles reported, each in (0, 1) (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99 when left
    /// out; filled in only when there are quantities).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(schema_with = schema::probabilities, required = false)]
    pub probabilities: Option<Vec<f64>>,
    /// Surrogate draws of pc, collocation and adaptive solvers for the QoI distributions (20,000 when left out;
    /// filled in only when there are quantities); a solver's own `draws` overrides it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(required = false, minimum = 100, maximum = 1000000, value_type = u64)]
    pub draws: Option<u64>,
    /// The correlation matrix of the uncertain parameters' normal scores, in `uncertain` order (a Gaussian
    /// copula): symmetric, unit diagonal, positive definite. Every germ is then Gaussian. None when left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(schema_with = schema::correlation, required = false)]
    pub correlation: Option<Vec<Vec<f64>>>,
    /// First-order and total Sobol indices of every output series from each solver that can (pc,
    /// collocation, mc); refused with a `correlation`. False when left out.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    #[schema(required = false)]
    pub sensitivity: bool,
    /// A speed sweep: the whole study at each value of one deterministic model parameter. Each solver entry of
    /// the result then has `sweep` (per point QoI statistics) instead of `series`, and the result has no `t`.
    /// The quantities default to `rms(dte)` and `dynamic_factor`. None when left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(required = false)]
    pub sweep: Option<SweepSpec>,
}

/// The values a sweep runs at: `values`, or `from`, `to`, `points` and `spacing`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// The swept model parameter's API name (typically `motor_speed_rpm`); not an uncertain one.
    pub parameter: String,
    /// The values, each in the parameter's domain (instead of `from`/`to`/`points`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(required = false, min_items = 2, max_items = 1000)]
    pub values: Option<Vec<f64>>,
    /// The first value (with `to` and `points`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(required = false)]
    pub from: Option<f64>,
    /// The last value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(required = false)]
    pub to: Option<f64>,
    /// How many values, both ends included.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(required = false, minimum = 2, maximum = 1000)]
    pub points: Option<u32>,
    /// `linear` or `log` (`linear` when left out; set only with `from`/`to`/`points`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(required = false)]
    pub spacing: Option<SweepSpacing>,
}

/// How a sweep's values are spaced between `from` and `to`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum SweepSpacing {
    /// Equal steps.
    Linear,
    /// Equal ratios (both ends positive).
    Log,
}

impl SweepSpec {
    /// The swept values, in order.
    pub fn swept_values(&self) -> Vec<f64> {
        use crate::uq::sweep::{values, Spacing};
        match (&self.values, self.from, self.to, self.points) {
            (Some(v), ..) => v.clone(),
            (None, Some(from), Some(to), Some(points)) => {
                let spacing = match self.spacing.unwrap_or(SweepSpacing::Linear) {
                    SweepSpacing::Linear => Spacing::Linear,
                    SweepSpacing::Log => Spacing::Log,
                };
                values(from, to, points as usize, spacing)
            }
            // The validator refuses any other shape.
            _ => Vec::new(),
        }
    }
}

/// The `model` of a spec: overrides of preset values by parameter name, and the mesh's contact model.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelSpec {
    /// `linear` (the paper's, also when left out; the normalised spec then leaves it out) or `backlash`.
    #[serde(default, skip_serializing_if = "MeshContactSpec::is_linear")]
    pub mesh_contact: MeshContactSpec,
    /// The backlash mesh's total clearance along the line of action (m, > 0; 1e-4 when left out with
    /// `mesh_contact = "backlash"`, refused with the linear mesh).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backlash: Option<f64>,
    /// Overrides of preset values, by the API names of docs/MODEL.md.
    #[serde(flatten)]
    pub parameters: BTreeMap<String, f64>,
}

impl ModelSpec {
    /// The numerics' contact model.
    pub fn contact(&self) -> crate::model::MeshContact {
        match self.mesh_contact {
            MeshContactSpec::Linear => crate::model::MeshContact::Linear,
            MeshContactSpec::Backlash => crate::model::MeshContact::Backlash(self.backlash.unwrap_or(DEFAULT_BACKLASH)),
        }
    }
}

/// The backlash of a backlash mesh when `model.backlash` is left out (m).
pub const DEFAULT_BACKLASH: f64 = 1e-4;

/// The largest backlash accepted (m): a centimetre, far past any gear's clearance.
pub const MAX_BACKLASH: f64 = 1e-2;

/// How the teeth carry the mesh force (docs/MODEL.md, *Contact loss*).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MeshContactSpec {
    /// The paper's linear mesh, whose force may turn negative where teeth would separate.
    #[default]
    Linear,
    /// The backlash mesh: the teeth separate, and touch on the back flanks past the backlash.
    Backlash,
}

impl MeshContactSpec {
    /// Whether this is the linear mesh (the default, left out of a normalised spec).
    pub fn is_linear(&self) -> bool {
        *self == MeshContactSpec::Linear
    }

    /// The API name.
    pub fn name(&self) -> &'static str {
        match self {
            MeshContactSpec::Linear => "linear",
            MeshContactSpec::Backlash => "backlash",
        }
    }
}

/// One quantity of interest: a statistic of an output over a window of mesh periods, or `dynamic_factor` or
/// `contact_loss` (which take no statistic).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct QuantitySpec {
    /// A coordinate, `dte`, `mesh_force`, `dynamic_factor` or `contact_loss`.
    #[schema(schema_with = schema::quantity_output)]
    pub output: String,
    /// `rms`, `peak_to_peak`, `max`, `min` or `max_abs`; required for a series output, refused for
    /// `dynamic_factor` and `contact_loss`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(required = false, schema_with = schema::statistic)]
    pub statistic: Option<String>,
    /// The mesh periods it is taken over (the last 20 %, from floor(0.8 mesh_periods), when left out).
    #[schema(required = false)]
    pub window: WindowSpec,
    /// Thresholds t of the exceedance probabilities P(QoI > t), finite (none when left out).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(required = false, max_items = 64)]
    pub thresholds: Vec<f64>,
    /// Unique among the quantities (`rms(dte)`, `dynamic_factor`, ... when left out).
    #[schema(required = false, min_length = 1, max_length = 64)]
    pub label: String,
}

/// A window of whole mesh periods: steps from `from_period * steps_per_period` to `to_period *
/// steps_per_period`, inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WindowSpec {
    /// First mesh period, at least 0 and below `to_period`.
    #[schema(minimum = 0)]
    pub from_period: u32,
    /// Last mesh period, at most the job's `mesh_periods`.
    #[schema(minimum = 1)]
    pub to_period: u32,
}

/// The time grid: whole mesh periods, a whole number of steps in each.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TimeSpec {
    /// Number of mesh periods (100 when left out); mesh periods x steps per period is at most `max_steps`.
    #[schema(required = false, minimum = 1, maximum = 1000000)]
    pub mesh_periods: u32,
    /// Steps per mesh period (100 when left out).
    #[schema(required = false, minimum = 2, maximum = 1000000)]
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
    /// Gaussian; mean +/- 5 std must stay inside the parameter's domain.
    Normal {
        /// The mean.
        mean: f64,
        /// The standard deviation, greater than 0.
        #[schema(exclusive_minimum = 0)]
        std: f64,
    },
    /// Uniform on [low, high], low < high, both inside the parameter's domain.
    Uniform {
        /// The lower bound.
        low: f64,
        /// The upper bound, greater than low.
        high: f64,
    },
    /// Log-normal with the mean and std of the parameter itself (mean > 0); a Gaussian germ.
    Lognormal {
        /// The mean, greater than 0.
        #[schema(exclusive_minimum = 0)]
        mean: f64,
        /// The standard deviation, greater than 0.
        #[schema(exclusive_minimum = 0)]
        std: f64,
    },
    /// A normal (mean and std of the parent) truncated to [low, high], which must keep at least 1e-12 of its
    /// probability; a uniform germ through the inverse CDF.
    #[serde(rename = "truncated_normal")]
    TruncatedNormal {
        /// The parent's mean.
        mean: f64,
        /// The parent's standard deviation, greater than 0.
        #[schema(exclusive_minimum = 0)]
        std: f64,
        /// The lower bound.
        low: f64,
        /// The upper bound, greater than low.
        high: f64,
    },
    /// Beta on [low, high]: density proportional to (x - low)^(alpha - 1) (high - x)^(beta - 1); a Jacobi germ.
    Beta {
        /// Greater than 0.
        #[schema(exclusive_minimum = 0)]
        alpha: f64,
        /// Greater than 0.
        #[schema(exclusive_minimum = 0)]
        beta: f64,
        /// The lower bound.
        low: f64,
        /// The upper bound, greater than low.
        high: f64,
    },
    /// Gamma: low + scale g with g ~ Gamma(shape, 1); a Laguerre germ.
    Gamma {
        /// Greater than 0.
        #[schema(exclusive_minimum = 0)]
        shape: f64,
        /// Greater than 0.
        #[schema(exclusive_minimum = 0)]
        scale: f64,
        /// The lower end of the support (0 when left out).
        #[serde(default)]
        #[schema(required = false)]
        low: f64,
    },
    /// Triangular on [low, high] with its peak at mode; a uniform germ through the inverse CDF.
    Triangular {
        /// The lower bound.
        low: f64,
        /// The peak, in [low, high].
        mode: f64,
        /// The upper bound, greater than low.
        high: f64,
    },
}

impl DistributionSpec {
    /// The numerics' distribution.
    pub fn distribution(&self) -> crate::uq::Distribution {
        use crate::uq::Distribution as D;
        match *self {
            DistributionSpec::Normal { mean, std } => D::Normal { mean, std },
            DistributionSpec::Uniform { low, high } => D::Uniform { low, high },
            DistributionSpec::Lognormal { mean, std } => D::LogNormal { mean, std },
            DistributionSpec::TruncatedNormal { mean, std, low, high } => D::TruncatedNormal { mean, std, low, high },
            DistributionSpec::Beta { alpha, beta, low, high } => D::Beta { alpha, beta, low, high },
            DistributionSpec::Gamma { shape, scale, low } => D::Gamma { shape, scale, low },
            DistributionSpec::Triangular { low, mode, high } => D::Triangular { low, mode, high },
        }
    }
}

/// A solver with its settings and label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "method", rename_all = "lowercase", deny_unknown_fields)]
pub enum SolverSpec {
    /// Intrusive Galerkin polynomial chaos.
    Pc {
        /// Total polynomial order; 8 x the basis size (in the job's germs) is at most `max_galerkin_size`.
        #[schema(minimum = 0)]
        order: u32,
        /// Unique in the job (`pc-<order>` when left out).
        #[schema(required = false, min_length = 1, max_length = 64)]
        label: String,
        /// Surrogate draws of this solver's QoI distributions (the job's `draws` when left out).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(required = false, minimum = 100, maximum = 1000000, value_type = u64)]
        draws: Option<u64>,
        /// Seed of this solver's surrogate draws (0 when left out).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(required = false, minimum = 0, maximum = 18446744073709549568.0, value_type = u64)]
        seed: Option<u64>,
    },
    /// Monte Carlo.
    Mc {
        /// Samples; samples x steps counts towards `max_sample_steps`.
        #[schema(minimum = 2)]
        samples: u64,
        /// Seed of the sample stream (0 when left out).
        #[schema(required = false, minimum = 0, maximum = 18446744073709549568.0)]
        seed: u64,
        /// Unique in the job (`mc-<samples>` when left out).
        #[schema(required = false, min_length = 1, max_length = 64)]
        label: String,
        /// Where the samples go: `random` (independent draws, also when left out; the normalised spec then
        /// leaves it out), `lhs` (Latin hypercube) or `sobol` (Owen-scrambled Sobol points, at most 16 germs).
        /// `lhs` and `sobol` are refused with `sensitivity`.
        #[serde(default, skip_serializing_if = "SamplingSpec::is_random")]
        #[schema(required = false)]
        sampling: SamplingSpec,
        /// Independent randomisations of an `lhs` or `sobol` design, whose spread gives the standard errors
        /// (16 when left out; at least 2, `samples` a multiple of it with at least 2 samples in each); refused
        /// with `random`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(required = false, minimum = 2, value_type = u64)]
        replicates: Option<u64>,
        /// With `sensitivity`, the runs the pick-freeze estimators cost: samples x (parameters + 2). Set by
        /// the service in the normalised spec; ignored when sent.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(required = false)]
        sensitivity_runs: Option<u64>,
    },
    /// Tensor Gauss collocation.
    Collocation {
        /// Nodes in each germ; nodes ^ germs is at most `max_collocation_runs`, and 2 x that x steps counts
        /// towards `max_sample_steps`.
        #[schema(minimum = 1, maximum = 4096)]
        nodes: u32,
        /// Unique in the job (`collocation-<nodes>` when left out).
        #[schema(required = false, min_length = 1, max_length = 64)]
        label: String,
        /// Surrogate draws of this solver's QoI distributions (the job's `draws` when left out).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(required = false, minimum = 100, maximum = 1000000, value_type = u64)]
        draws: Option<u64>,
        /// Seed of this solver's surrogate draws (0 when left out).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(required = false, minimum = 0, maximum = 18446744073709549568.0, value_type = u64)]
        seed: Option<u64>,
    },
    /// Adaptive multi-element collocation to a relative L2 tolerance, within a run budget.
    Adaptive {
        /// Relative L2 tolerance (1e-3 when left out).
        #[schema(required = false, minimum = 1e-8, maximum = 0.5)]
        tolerance: f64,
        /// Run budget (20,000 within the limits when left out), at least what the initial partition in the
        /// job's germs needs; max_runs x steps counts towards `max_sample_steps`.
        #[schema(required = false)]
        max_runs: u64,
        /// Unique in the job (`adaptive-<tolerance>` when left out).
        #[schema(required = false, min_length = 1, max_length = 64)]
        label: String,
        /// Surrogate draws of this solver's QoI distributions (the job's `draws` when left out).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(required = false, minimum = 100, maximum = 1000000, value_type = u64)]
        draws: Option<u64>,
        /// Seed of this solver's surrogate draws (0 when left out).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(required = false, minimum = 0, maximum = 18446744073709549568.0, value_type = u64)]
        seed: Option<u64>,
    },
    /// Floquet stability scan of each uncertain parameter (no series).
    Stability {
        /// Points of each scan (241 when left out).
        #[schema(required = false, minimum = 2, maximum = 100001)]
        points: u32,
        /// Half-width of each scan in standard deviations (6 when left out).
        #[schema(required = false, exclusive_minimum = 0, maximum = 10)]
        sigmas: f64,
        /// The period map (`exact` when left out).
        #[schema(required = false)]
        scheme: StabilityScheme,
        /// Unique in the job (`stability` when left out).
        #[schema(required = false, min_length = 1, max_length = 64)]
        label: String,
    },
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

    /// The solver's own surrogate draws and their seed, each None when the spec leaves it out (always None for
    /// mc, whose distributions come from its samples, and stability).
    pub fn surrogate_draws(&self) -> (Option<u64>, Option<u64>) {
        match *self {
            SolverSpec::Pc { draws, seed, .. }
            | SolverSpec::Collocation { draws, seed, .. }
            | SolverSpec::Adaptive { draws, seed, .. } => (draws, seed),
            SolverSpec::Mc { .. } | SolverSpec::Stability { .. } => (None, None),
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

/// How a Monte Carlo solver places its samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum SamplingSpec {
    /// Independent draws, one seeded stream per sample.
    #[default]
    Random,
    /// Latin hypercube, in replicates.
    Lhs,
    /// Owen-scrambled Sobol points, in replicates.
    Sobol,
}

impl SamplingSpec {
    /// Whether this is random sampling (the default, left out of a normalised spec).
    pub fn is_random(&self) -> bool {
        *self == SamplingSpec::Random
    }

    /// The numerics' sampling.
    pub fn sampling(&self) -> crate::uq::designs::Sampling {
        use crate::uq::designs::Sampling;
        match self {
            SamplingSpec::Random => Sampling::Random,
            SamplingSpec::Lhs => Sampling::Lhs,
            SamplingSpec::Sobol => Sampling::Sobol,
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
