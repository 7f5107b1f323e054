//! Between the spec's quantities and the numerics' [`Request`], and from the numerics' summaries to the
//! result's `quantities` object.

use indexmap::IndexMap;

use super::result::{ExceedanceResult, HistogramResult, QuantityResult};
use super::spec::{JobSpec, QuantitySpec, SolverSpec};
use crate::model::output_by_name;
use crate::uq::qoi::{Output, Qoi, Quantity, Request, Source, Statistic, Summary, Wanted, Window};
use crate::uq::qoi::{DEFAULT_DRAWS, DEFAULT_PROBABILITIES};

/// The numerics' request of a validated spec: its derived outputs (in spec order), its quantities, the
/// contact check over the default window, and the job's surrogate draws (seeded with 0; [`for_solver`] gives
/// a solver's own).
pub fn request(spec: &JobSpec) -> Result<Request, String> {
    let (periods, spp) = (spec.time.mesh_periods, spec.time.steps_per_period);
    let outputs = spec.outputs.iter().filter_map(|name| output_by_name(name)).filter(|o| o.needs_mesh()).collect();
    let quantities = spec.quantities.iter().map(|q| wanted(q, spp)).collect::<Result<_, _>>()?;
    Ok(Request {
        outputs,
        quantities,
        probabilities: spec.probabilities.clone().unwrap_or_else(|| DEFAULT_PROBABILITIES.to_vec()),
        draws: spec.draws.unwrap_or(DEFAULT_DRAWS),
        seed: 0,
        contact_window: Some(Window::default_for(periods, spp)),
    })
}

/// The request of the job's solver `solver`: the job's, with the solver's own `draws` and `seed` where it
/// gives them.
pub fn for_solver(request: &Request, solver: &SolverSpec) -> Request {
    let (draws, seed) = solver.surrogate_draws();
    Request { draws: draws.unwrap_or(request.draws), seed: seed.unwrap_or(request.seed), ..request.clone() }
}

/// One quantity of the spec as the numerics take it.
fn wanted(q: &QuantitySpec, steps_per_period: u32) -> Result<Wanted, String> {
    let quantity = match q.output.as_str() {
        "dynamic_factor" => Quantity::DynamicFactor,
        "contact_loss" => Quantity::ContactLoss,
        name => {
            let output: Output = output_by_name(name).ok_or_else(|| format!("unknown output {name}"))?;
            let statistic = q
                .statistic
                .as_deref()
                .and_then(Statistic::from_name)
                .ok_or_else(|| format!("quantity {} has no valid statistic", q.label))?;
            Quantity::Statistic { output, statistic }
        }
    };
    let window = Window::periods(q.window.from_period, q.window.to_period, steps_per_period);
    Ok(Wanted { qoi: Qoi { quantity, window }, thresholds: q.thresholds.clone() })
}

/// The result's `quantities` object: each summary under its quantity's label; None when the spec has none or
/// the solver gave none.
pub fn results(spec: &JobSpec, summaries: Vec<Summary>) -> Option<IndexMap<String, QuantityResult>> {
    if spec.quantities.is_empty() || summaries.len() != spec.quantities.len() {
        return None;
    }
    Some(spec.quantities.iter().zip(summaries).map(|(q, s)| (q.label.clone(), result(s))).collect())
}

/// One summary as the result shows it.
fn result(s: Summary) -> QuantityResult {
    // A probability's key is its shortest round-trip decimal form, which Rust's Display writes with no exponent.
    let key = |p: f64| format!("{p}");
    let intervals: IndexMap<String, [f64; 2]> =
        s.quantiles.iter().filter_map(|q| q.ci95.map(|(lo, hi)| (key(q.probability), [lo, hi]))).collect();
    QuantityResult {
        mean: s.mean,
        std: s.std,
        quantiles: s.quantiles.iter().map(|q| (key(q.probability), q.value)).collect(),
        quantiles_ci95: (!intervals.is_empty()).then_some(intervals),
        histogram: HistogramResult { edges: s.histogram.edges, density: s.histogram.density },
        exceedance: s
            .exceedance
            .iter()
            .map(|e| ExceedanceResult {
                threshold: e.threshold,
                probability: e.probability,
                ci95: e.ci95.map(|(lo, hi)| [lo, hi]),
            })
            .collect(),
        from: match s.from {
            Source::Samples => "samples",
            Source::Surrogate => "surrogate",
        }
        .to_string(),
        draws: s.draws,
        error_estimate: s.error_estimate,
    }
}
