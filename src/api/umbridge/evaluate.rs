//! One evaluation of the `gear` model: the coordinates from the job layer's run, the gear series and QoIs
//! from the same run's trajectory.

use std::sync::atomic::AtomicBool;

use super::config::{GearConfig, Output};
use super::UmbridgeError;
use crate::dynamics::Schedule;
use crate::jobs::{self, runner, JobControl, JobResult, JobSpec, RunError};
use crate::model::COORDINATES;
use crate::uq::{qoi, ParametricSystem};

/// The output vectors at `values` (checked against the config's parameters), in the config's order.
///
/// The coordinates are the series of [`jobs::run_job`] for [`GearConfig::job_spec`], bit for bit what
/// `gearuq run` gives for that spec. Gear series and QoIs are [`qoi::series`] and [`qoi::evaluate`] along
/// the same gear's trajectory from the reference integrator (the path the job's run is taken about; the two
/// agree to round-off). Runs on the caller's thread: call it on a blocking one.
pub(super) fn evaluate(
    config: &GearConfig,
    values: &[f64],
    cancel: &AtomicBool,
) -> Result<Vec<Vec<f64>>, UmbridgeError> {
    let spec = config.job_spec(values);
    let job = if spec.outputs.is_empty() {
        None
    } else {
        Some(jobs::run_job(&spec, "umbridge", &JobControl::local(&|_| {}, cancel)).map_err(|e| run_error(e, values))?)
    };
    let path = if config.needs_trajectory() { Some(Trajectory::of(&spec, values)?) } else { None };
    config
        .outputs
        .iter()
        .map(|output| match (*output, &job, &path) {
            (Output::Coordinate(i), Some(job), _) => coordinate(job, COORDINATES[i]),
            (Output::GearSeries(series), _, Some(path)) => {
                qoi::series(series, path.mesh.as_ref(), &path.schedule, &path.flat).map_err(qoi_error)
            }
            (Output::Qoi(quantity), _, Some(path)) => {
                let value = qoi::evaluate(&config.qoi(quantity), path.mesh.as_ref(), &path.schedule, &path.flat);
                value.map(|v| vec![v]).map_err(qoi_error)
            }
            _ => Err(UmbridgeError::Internal(format!("no run computed output {output:?}"))),
        })
        .collect()
}

/// The job's series of one coordinate (its mean: the one-node rule's only run).
fn coordinate(job: &JobResult, name: &str) -> Result<Vec<f64>, UmbridgeError> {
    let solver = job.solvers.first().ok_or_else(|| UmbridgeError::Internal("the run gave no solver".into()))?;
    let series = solver.series.get(name).ok_or_else(|| UmbridgeError::Internal(format!("the run gave no {name}")))?;
    Ok(series.mean.clone())
}

/// One run's recorded trajectory with what the gear quantities need.
struct Trajectory {
    schedule: Schedule,
    mesh: Option<qoi::Mesh>,
    /// The dynamic component at every grid point, point-major.
    flat: Vec<f64>,
}

impl Trajectory {
    /// The trajectory of the spec's gear at `values` of its uncertain parameters.
    fn of(spec: &JobSpec, values: &[f64]) -> Result<Trajectory, UmbridgeError> {
        let prepared = runner::prepare(spec).map_err(|e| run_error(e, values))?;
        let linear = prepared.model.system_at(values).map_err(|why| {
            UmbridgeError::InvalidInput(format!("the model cannot be built at input {values:?}: {why}"))
        })?;
        let mesh = prepared.model.mesh(values, &linear);
        let flat = qoi::integrate_meshed(&linear, mesh.as_ref(), &prepared.schedule)
            .map_err(|e| UmbridgeError::InvalidInput(format!("the model failed at input {values:?}: {e}")))?;
        Ok(Trajectory { schedule: prepared.schedule, mesh, flat })
    }
}

/// A failed run as UM-Bridge's error: the model's failure at this input (divergence, a gear that cannot be
/// built) is the input's; anything else is the server's, logged.
fn run_error(e: RunError, values: &[f64]) -> UmbridgeError {
    match e {
        RunError::Solver { source, .. } => {
            UmbridgeError::InvalidInput(format!("the model failed at input {values:?}: {source}"))
        }
        e => {
            tracing::error!(error = %e, "umbridge evaluation failed");
            UmbridgeError::Internal("the evaluation failed; the service's log has why".into())
        }
    }
}

/// A QoI that could not be evaluated: the server's fault (the config was checked).
fn qoi_error(e: qoi::QoiError) -> UmbridgeError {
    tracing::error!(error = %e, "umbridge QoI failed");
    UmbridgeError::Internal(format!("the output could not be evaluated: {e}"))
}
