//! The result document of API.md.

use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

/// A job's result: the time grid and each solver's series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct JobResult {
    /// The job's id (a fresh one for `gearuq run`).
    pub job_id: String,
    /// Time of every grid point, s.
    pub t: Vec<f64>,
    /// One entry per solver, in the spec's order.
    pub solvers: Vec<SolverResult>,
}

/// One solver's output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SolverResult {
    /// The solver's label.
    pub label: String,
    /// `pc`, `mc` or `collocation`.
    pub method: String,
    /// Wall time of the solver, s.
    pub elapsed_s: f64,
    /// Mean and std of the dynamic component, per coordinate (m or rad), in the order of Q.
    #[schema(value_type = Object)]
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
        SolverResult {
            label: self.label.clone(),
            method: self.method.clone(),
            elapsed_s: self.elapsed_s,
            series: IndexMap::new(),
            samples: self.samples,
            error_estimate: self.error_estimate,
            runs: self.runs,
            system_size: self.system_size,
            warnings: self.warnings.clone(),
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
                })
            })
    }
}
