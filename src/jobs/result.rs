//! The result document of docs/API.md.

use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

/// A job's result: the time grid and each solver's series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct JobResult {
    /// The job's id (a fresh one for `gearuq run`).
    pub job_id: String,
    /// Time of every grid point, s (absent for a sweep, whose points each have their own grid).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(required = false)]
    pub t: Vec<f64>,
    /// One entry per solver, in the spec's order.
    #[serde(serialize_with = "super::sweep_result::serialize_solvers")]
    pub solvers: Vec<SolverResult>,
}

/// One solver's output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SolverResult {
    /// The solver's label.
    pub label: String,
    /// `pc`, `mc`, `collocation`, `adaptive` or `stability`.
    pub method: String,
    /// Wall time of the solver, s.
    pub elapsed_s: f64,
    /// Mean and std of the dynamic component, per coordinate (m or rad), in the order of Q (absent in a sweep).
    #[serde(default)]
    #[schema(value_type = Object, required = false)]
    pub series: IndexMap<String, SeriesResult>,
    /// Monte Carlo sample count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<u64>,
    /// The solver's estimate of its relative L2 error (the larger of mean and std over the series).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_estimate: Option<f64>,
    /// Deterministic runs made (1 coupled run for PC).
    pub runs: u64,
    /// Unknowns of each integrated system (8 (N + 1) for PC).
    pub system_size: usize,
    /// Caveats about these numbers, if any (for example far-tail quadrature nodes that grew large).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// The adaptive solver's final elements.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elements: Option<Vec<ElementResult>>,
    /// The adaptive solver's bookkeeping.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<AdaptiveResult>,
    /// The stability map of the first uncertain parameter (the stability solver; its `series` is empty).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stability: Option<StabilityResult>,
    /// The stability maps of the other uncertain parameters, each scanned with the rest at their means.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stability_others: Option<Vec<StabilityResult>>,
    /// Sobol indices of every output series and quantity (with `sensitivity: true`, from pc, collocation and
    /// mc).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensitivity: Option<SensitivityResult>,
    /// The distribution of each quantity of the spec, by label (absent when the spec has none, and for a
    /// Monte Carlo run split over workers, which keeps no per-sample values).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub quantities: Option<IndexMap<String, QuantityResult>>,
    /// A sweep's curve: per point, the QoIs' statistics (a sweep job's entries have this instead of `series`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<super::sweep_result::SweepResult>,
}

/// First-order and total Sobol indices, one per uncertain parameter, of every output series aggregated over
/// the grid, and of every quantity of interest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SensitivityResult {
    /// The uncertain parameters, in `uncertain` order: the order of every index list.
    pub parameters: Vec<String>,
    /// Per output (in the order of `series`, `dte` and `mesh_force` included): an `IndicesResult` each.
    #[schema(value_type = Object)]
    pub outputs: IndexMap<String, IndicesResult>,
    /// Per quantity of the spec, by label (absent when the spec has none): an `IndicesResult` each.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub quantities: Option<IndexMap<String, IndicesResult>>,
}

impl SensitivityResult {
    /// Every number of it, for the finiteness check.
    fn numbers(&self) -> impl Iterator<Item = f64> + '_ {
        self.outputs.values().chain(self.quantities.iter().flat_map(|q| q.values())).flat_map(|i| {
            i.first_order
                .iter()
                .chain(&i.total)
                .copied()
                .chain(i.first_order_ci95.iter().chain(&i.total_ci95).flatten().flatten().copied())
        })
    }
}

/// The indices of one output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct IndicesResult {
    /// First-order indices `Var(E[Y | x_i]) / Var(Y)`.
    pub first_order: Vec<f64>,
    /// Total indices `E[Var(Y | x_~i)] / Var(Y)`.
    pub total: Vec<f64>,
    /// 95 % intervals of the first-order indices (Monte Carlo).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_order_ci95: Option<Vec<[f64; 2]>>,
    /// 95 % intervals of the total indices (Monte Carlo).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub total_ci95: Option<Vec<[f64; 2]>>,
}

/// The distribution of one quantity of interest over the uncertain inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct QuantityResult {
    /// The mean: of the samples (mc), or by the method's own rule (pc, collocation, adaptive).
    pub mean: f64,
    /// The standard deviation (n - 1 form for samples), likewise.
    pub std: f64,
    /// The quantile of each probability, keyed by the probability's shortest decimal form (`"0.05"`), from the
    /// samples or draws by linear interpolation between order statistics.
    #[schema(value_type = Object)]
    pub quantiles: IndexMap<String, f64>,
    /// 95 % intervals of the quantiles from order statistics, same keys (mc only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub quantiles_ci95: Option<IndexMap<String, [f64; 2]>>,
    /// A density histogram of the samples or draws.
    pub histogram: HistogramResult,
    /// `P(QoI > threshold)` for each threshold of the spec.
    pub exceedance: Vec<ExceedanceResult>,
    /// `samples` (mc) or `surrogate` (draws of the method's surrogate).
    pub from: String,
    /// Samples or draws the distribution was taken from.
    pub draws: u64,
    /// The method's bound on the relative error of `mean` and `std` (the larger; adaptive only, whose
    /// tolerance governs it). The mean's error is relative to the larger of `|mean|` and `std`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_estimate: Option<f64>,
}

/// A density histogram: 40 equal bins from the smallest to the largest value, the last bin closed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct HistogramResult {
    /// Bin edges (one more than the bins).
    pub edges: Vec<f64>,
    /// Density of each bin (it integrates to 1).
    pub density: Vec<f64>,
}

/// One exceedance probability.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ExceedanceResult {
    /// The threshold.
    pub threshold: f64,
    /// `P(QoI > threshold)`, strict.
    pub probability: f64,
    /// Wilson's 95 % interval (mc only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ci95: Option<[f64; 2]>,
}

impl QuantityResult {
    /// Every number of it, for the finiteness check.
    fn numbers(&self) -> impl Iterator<Item = f64> + '_ {
        [self.mean, self.std]
            .into_iter()
            .chain(self.error_estimate)
            .chain(self.quantiles.values().copied())
            .chain(self.quantiles_ci95.iter().flat_map(|m| m.values().flatten().copied()))
            .chain(self.histogram.edges.iter().chain(&self.histogram.density).copied())
            .chain(
                self.exceedance
                    .iter()
                    .flat_map(|e| [e.threshold, e.probability].into_iter().chain(e.ci95.into_iter().flatten())),
            )
    }
}

/// One element of an adaptive partition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ElementResult {
    /// `[low, high]` of each uncertain parameter, in its own units.
    pub bounds: Vec<[f64; 2]>,
    /// `[low, high]` of each germ.
    pub germ_bounds: Vec<[f64; 2]>,
    /// The element's probability.
    pub probability: f64,
    /// The element's share of the error estimate.
    pub indicator: f64,
    /// Left out because a node diverged and its mass is negligible (accounted for in the estimate).
    pub excluded: bool,
}

/// The adaptive solver's bookkeeping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct AdaptiveResult {
    /// Whether the estimate met the tolerance within the run budget.
    pub converged: bool,
    /// Number of elements.
    pub elements: usize,
    /// Where Gaussian germs are truncated (|xi|).
    pub truncation: f64,
    /// Probability beyond the truncation (its possible contribution is in the estimate).
    pub tail_probability: f64,
    /// Probability of excluded elements (likewise in the estimate).
    pub excluded_probability: f64,
}

/// A Floquet stability map of one parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct StabilityResult {
    /// The parameter's API name.
    pub parameter: String,
    /// Scanned values, ascending, in the parameter's units.
    pub values: Vec<f64>,
    /// Largest Floquet multiplier modulus at each value (rigid-body mode excluded).
    pub max_multiplier: Vec<f64>,
    /// `[low, high]` intervals where the largest multiplier exceeds 1.
    pub unstable_intervals: Vec<[f64; 2]>,
    /// Probability that the parameter falls in an unstable interval.
    pub probability_unstable: f64,
    /// `[low, high]` of the scan.
    pub range: [f64; 2],
    /// Direct-integration checks: the per-period growth of a long run at each interval's most unstable value.
    pub checks: Vec<StabilityCheck>,
}

/// A direct-integration check of a multiplier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct StabilityCheck {
    /// The parameter value.
    pub value: f64,
    /// The largest multiplier modulus (exact exponentials).
    pub multiplier: f64,
    /// The largest multiplier modulus of the Newmark scheme's period map.
    pub newmark_multiplier: f64,
    /// The per-period growth factor of a long Newmark run there.
    pub integrated: f64,
}

/// Series of one coordinate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SeriesResult {
    /// Mean at every t.
    pub mean: Vec<f64>,
    /// Standard deviation at every t.
    pub std: Vec<f64>,
    /// Standard error of the mean (Monte Carlo).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_stderr: Option<Vec<f64>>,
    /// Standard error of the std (Monte Carlo).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std_stderr: Option<Vec<f64>>,
}

impl SolverResult {
    /// The same solver entry with no series (for metadata, and for views that pick their own series).
    pub fn without_series(&self) -> SolverResult {
        // Destructured field by field (no `..`), so a new field is a compile error here rather than lost.
        let SolverResult {
            label,
            method,
            elapsed_s,
            series: _,
            samples,
            error_estimate,
            runs,
            system_size,
            warnings,
            elements,
            adaptive,
            stability,
            stability_others,
            sensitivity,
            quantities,
            sweep,
        } = self;
        SolverResult {
            label: label.clone(),
            method: method.clone(),
            elapsed_s: *elapsed_s,
            series: IndexMap::new(),
            samples: *samples,
            error_estimate: *error_estimate,
            runs: *runs,
            system_size: *system_size,
            warnings: warnings.clone(),
            elements: elements.clone(),
            adaptive: adaptive.clone(),
            stability: stability.clone(),
            stability_others: stability_others.clone(),
            sensitivity: sensitivity.clone(),
            quantities: quantities.clone(),
            sweep: sweep.clone(),
        }
    }
}

impl JobResult {
    /// Whether every number in the result is finite (the numerics guarantee it; the store checks it again).
    pub fn is_finite(&self) -> bool {
        self.t.iter().all(|x| x.is_finite())
            && self.solvers.iter().all(|s| {
                s.series.values().all(|r| {
                    r.mean.iter().chain(&r.std).all(|x| x.is_finite())
                        && r.mean_stderr.iter().chain(&r.std_stderr).flatten().all(|x| x.is_finite())
                }) && s.quantities.iter().flat_map(|q| q.values()).all(|q| q.numbers().all(f64::is_finite))
                    && s.sensitivity.iter().all(|i| i.numbers().all(f64::is_finite))
                    && s.sweep.as_ref().is_none_or(|w| w.is_finite())
            })
    }
}
