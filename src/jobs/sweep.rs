//! A sweep job: every solver at each value of the swept parameter, on that point's own time grid, keeping the
//! QoIs' statistics. A point is a unit of work ([`run_point`]) that any worker may compute; the job's result
//! folds the points in point order ([`assemble`]), so where each ran changes no bit.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use indexmap::IndexMap;
use rayon::prelude::*;

use super::result::{JobResult, SolverResult};
use super::runner::{method, prepare, BlockError, JobControl, RunError};
use super::spec::JobSpec;
use super::sweep_result::{PointQuantity, PointResult, PointSolver, Resonance, SweepQuantity, SweepResult};
use crate::model::{natural_frequencies, Parameter};
use crate::uq::sweep::{crossings, point, PointOutcome};
use crate::uq::Control;

/// Harmonics of the mesh frequency whose crossings with the natural frequencies are marked.
const HARMONICS: u32 = 3;

/// Runs one point of a validated sweep spec: the spec with the swept parameter set to its `index`-th value,
/// every solver in order. A diverged solver is an outcome of the point; any other failure fails the job.
pub fn run_point(spec: &JobSpec, index: usize, control: &dyn Control) -> Result<PointResult, RunError> {
    let sweep = spec.sweep.as_ref().ok_or_else(|| RunError::Invalid("the spec has no sweep".into()))?;
    let value =
        *sweep.swept_values().get(index).ok_or_else(|| RunError::Invalid(format!("the sweep has no point {index}")))?;
    let mut at = spec.clone();
    at.model.parameters.insert(sweep.parameter.clone(), value);
    at.sweep = None;
    // QoIs only: no coordinate or derived series is integrated into power sums.
    at.outputs.clear();
    let prepared = prepare(&at)?;
    let nominal = &prepared.model.base;
    let frequencies = natural_frequencies(nominal)
        .map_err(|why| RunError::Invalid(format!("{} = {value}: {why}", sweep.parameter)))?;
    let mesh_frequency_hz = nominal.get(Parameter::MotorSpeedRpm) * nominal.get(Parameter::TeethPinion) / 60.0;
    let problem = prepared.problem();
    let mut solvers = Vec::with_capacity(spec.solvers.len());
    for (i, solver) in spec.solvers.iter().enumerate() {
        if control.cancelled() {
            return Err(RunError::Cancelled);
        }
        let share = Share { outer: control, start: i as f64, parts: spec.solvers.len() as f64 };
        let began = Instant::now();
        let request = super::quantities::for_solver(&prepared.request, solver);
        let outcome =
            point(&problem, &method(solver), &request, &share).map_err(|e| RunError::of_solver(solver.label(), e))?;
        let elapsed_s = began.elapsed().as_secs_f64();
        solvers.push(match outcome {
            PointOutcome::Done { quantities, runs, system_size, warnings } => PointSolver {
                elapsed_s,
                runs,
                system_size,
                warnings,
                quantities: Some(
                    quantities
                        .into_iter()
                        .map(|s| PointQuantity {
                            mean: s.mean,
                            std: s.std,
                            quantiles: s.quantiles.iter().map(|q| q.value).collect(),
                        })
                        .collect(),
                ),
                diverged: None,
            },
            PointOutcome::Diverged(why) => PointSolver {
                elapsed_s,
                runs: 0,
                system_size: 0,
                warnings: Vec::new(),
                quantities: None,
                diverged: Some(why),
            },
        });
    }
    control.report(1.0);
    Ok(PointResult { mesh_frequency_hz, natural_frequencies_hz: frequencies, solvers })
}

/// Runs a validated sweep spec: its points through the job's blocks when it has them (other workers, other
/// processes), else here, several at once; progress counts the points, a cancel stops between points.
pub fn run_sweep(spec: &JobSpec, job_id: &str, control: &JobControl) -> Result<JobResult, RunError> {
    let sweep = spec.sweep.as_ref().ok_or_else(|| RunError::Invalid("the spec has no sweep".into()))?;
    let n = sweep.swept_values().len();
    let job = JobShare { job: control };
    let points = match control.blocks {
        Some(blocks) => blocks.points(n, &job).map_err(|e| match e {
            BlockError::Cancelled => RunError::Cancelled,
            BlockError::Failed(why) => RunError::Blocks(why),
        })?,
        None => {
            let done = AtomicUsize::new(0);
            (0..n)
                .into_par_iter()
                .map(|k| {
                    if job.cancelled() {
                        return Err(RunError::Cancelled);
                    }
                    let quiet = Quiet { outer: &job };
                    let p = run_point(spec, k, &quiet)?;
                    job.report((done.fetch_add(1, Ordering::Relaxed) + 1) as f64 / n as f64);
                    Ok(p)
                })
                .collect::<Result<Vec<_>, _>>()?
        }
    };
    (control.on_progress)(1.0);
    Ok(assemble(spec, job_id, &points))
}

/// The result of a sweep from its points, in point order.
pub fn assemble(spec: &JobSpec, job_id: &str, points: &[PointResult]) -> JobResult {
    let sweep = spec.sweep.as_ref().expect("a sweep spec");
    let values = sweep.swept_values();
    let probabilities = spec.probabilities.clone().unwrap_or_default();
    let mesh: Vec<f64> = points.iter().map(|p| p.mesh_frequency_hz).collect();
    let frequencies: Vec<Vec<f64>> = points.iter().map(|p| p.natural_frequencies_hz.clone()).collect();
    let resonances = resonances(&sweep.parameter, &values, &mesh, &frequencies, spec);
    let solvers = spec
        .solvers
        .iter()
        .enumerate()
        .map(|(i, solver)| {
            let at: Vec<&PointSolver> = points.iter().map(|p| &p.solvers[i]).collect();
            let column = |f: &dyn Fn(&PointQuantity) -> f64, q: usize| -> Vec<Option<f64>> {
                at.iter().map(|s| s.quantities.as_ref().map(|qs| f(&qs[q]))).collect()
            };
            let quantities: IndexMap<String, SweepQuantity> = spec
                .quantities
                .iter()
                .enumerate()
                .map(|(q, spec_q)| {
                    let quantiles = probabilities
                        .iter()
                        .enumerate()
                        .map(|(k, &p)| (format!("{p}"), column(&|x| x.quantiles[k], q)))
                        .collect();
                    let stats = SweepQuantity { mean: column(&|x| x.mean, q), std: column(&|x| x.std, q), quantiles };
                    (spec_q.label.clone(), stats)
                })
                .collect();
            let mut warnings: IndexMap<String, Vec<f64>> = IndexMap::new();
            for (s, &v) in at.iter().zip(&values) {
                let diverged = s.diverged.iter().map(|d| format!("diverged: {d}"));
                for w in s.warnings.iter().cloned().chain(diverged) {
                    warnings.entry(w).or_default().push(v);
                }
            }
            SolverResult {
                label: solver.label().to_string(),
                method: solver.method().to_string(),
                elapsed_s: at.iter().map(|s| s.elapsed_s).sum(),
                series: IndexMap::new(),
                samples: match *solver {
                    super::spec::SolverSpec::Mc { samples, .. } => Some(samples),
                    _ => None,
                },
                error_estimate: None,
                runs: at.iter().map(|s| s.runs).sum(),
                system_size: at.iter().map(|s| s.system_size).max().unwrap_or(0),
                warnings: warnings
                    .into_iter()
                    .map(|(w, at)| format!("{} = {}: {w}", sweep.parameter, list(&at)))
                    .collect(),
                elements: None,
                adaptive: None,
                stability: None,
                stability_others: None,
                sensitivity: None,
                quantities: None,
                sweep: Some(SweepResult {
                    parameter: sweep.parameter.clone(),
                    values: values.clone(),
                    diverged: at.iter().map(|s| s.diverged.is_some()).collect(),
                    quantities,
                    mesh_frequency_hz: mesh.clone(),
                    natural_frequencies_hz: frequencies.clone(),
                    resonances: resonances.clone(),
                }),
            }
        })
        .collect();
    JobResult { job_id: job_id.to_string(), t: Vec::new(), solvers }
}

/// The swept values a message names: all of them up to 8, else the first 8 and how many more.
fn list(values: &[f64]) -> String {
    let shown: Vec<String> = values.iter().take(8).map(|v| format!("{v}")).collect();
    match values.len() {
        n if n > 8 => format!("{} and {} more", shown.join(", "), n - 8),
        _ => shown.join(", "),
    }
}

/// Where harmonics 1 to 3 of the mesh frequency meet a non-zero natural frequency inside the swept range: for
/// a speed sweep exactly (`rpm = 60 f / (h Z12)`, the frequencies not depending on the speed); for another
/// parameter, by linear interpolation of `h f_mesh - f_n` between the points where it changes sign.
// `mode` indexes each point's frequencies (`frequencies[j][mode]` over the points j), not one slice, so
// clippy's range-loop rewrite does not apply.
#[allow(clippy::needless_range_loop)]
fn resonances(
    parameter: &str,
    values: &[f64],
    mesh: &[f64],
    frequencies: &[Vec<f64>],
    spec: &JobSpec,
) -> Vec<Resonance> {
    let (low, high) = values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
    let mut out = Vec::new();
    if parameter == Parameter::MotorSpeedRpm.name() {
        let Some(first) = frequencies.first() else { return out };
        let teeth = spec
            .model
            .parameters
            .get(Parameter::TeethPinion.name())
            .copied()
            .unwrap_or_else(|| crate::model::ParameterSet::guerine2015().get(Parameter::TeethPinion));
        for c in crossings(first, teeth, HARMONICS) {
            if c.rpm >= low && c.rpm <= high {
                let mode = first.iter().position(|&f| f == c.frequency).unwrap_or(0);
                out.push(Resonance { value: c.rpm, harmonic: c.harmonic, frequency_hz: c.frequency, mode });
            }
        }
    } else {
        for h in 1..=HARMONICS {
            for mode in 1..frequencies.first().map_or(0, Vec::len) {
                for k in 1..values.len() {
                    let gap = |j: usize| h as f64 * mesh[j] - frequencies[j][mode];
                    let (a, b) = (gap(k - 1), gap(k));
                    if a == 0.0 || a * b < 0.0 {
                        let t = if a == b { 0.0 } else { a / (a - b) };
                        let value = values[k - 1] + t * (values[k] - values[k - 1]);
                        let frequency_hz =
                            frequencies[k - 1][mode] + t * (frequencies[k][mode] - frequencies[k - 1][mode]);
                        out.push(Resonance { value, harmonic: h, frequency_hz, mode });
                    }
                }
            }
        }
    }
    out.sort_by(|a, b| a.value.total_cmp(&b.value));
    out
}

/// A solver's share of a point's progress.
struct Share<'a> {
    outer: &'a dyn Control,
    start: f64,
    parts: f64,
}

impl Control for Share<'_> {
    fn report(&self, fraction: f64) {
        self.outer.report((self.start + fraction.clamp(0.0, 1.0)) / self.parts);
    }
    fn cancelled(&self) -> bool {
        self.outer.cancelled()
    }
}

/// A point run among others: its own progress is not the job's (the job counts finished points).
struct Quiet<'a> {
    outer: &'a dyn Control,
}

impl Control for Quiet<'_> {
    fn report(&self, _: f64) {}
    fn cancelled(&self) -> bool {
        self.outer.cancelled()
    }
}

/// The job's control as a solver's.
struct JobShare<'a, 'b> {
    job: &'a JobControl<'b>,
}

impl Control for JobShare<'_, '_> {
    fn report(&self, fraction: f64) {
        (self.job.on_progress)(fraction.clamp(0.0, 1.0));
    }
    fn cancelled(&self) -> bool {
        self.job.cancel.load(Ordering::Relaxed)
    }
}
