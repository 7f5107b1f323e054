//! The `solvers` list: one check per method, each returning the normalised solver (defaults filled in, a
//! label given) and the sample-steps it adds to the job's budget.

use std::collections::HashSet;

use serde_json::{Map, Value};

use super::checker::{join, kind, Checker};
use super::quantities::{MAX_DRAWS, MIN_DRAWS};
use crate::jobs::spec::{Limits, SamplingSpec, SolverSpec, StabilityScheme};
use crate::uq::basis::Basis;
use crate::uq::Distribution;

/// Longest solver label, in characters.
const MAX_LABEL_CHARS: usize = 64;
/// Unknowns of the coupled Galerkin system per basis polynomial: the gear's 8 degrees of freedom.
const GALERKIN_UNKNOWNS_PER_TERM: u128 = 8;
/// Fewest Monte Carlo samples (a standard deviation needs two).
const MIN_MC_SAMPLES: u64 = 2;
/// The Monte Carlo seed when the spec gives none.
const DEFAULT_MC_SEED: u64 = 0;
/// Most collocation nodes in each germ.
const MAX_COLLOCATION_NODES: u64 = 4096;
/// Rules a collocation solver runs: its own and the next coarser one (for its error estimate), so each of its
/// runs counts twice in the sample-step budget.
const COLLOCATION_RULES: u64 = 2;
/// The adaptive solver's relative L2 tolerance when the spec gives none, and the range a spec may ask for.
const DEFAULT_TOLERANCE: f64 = 1e-3;
const MIN_TOLERANCE: f64 = 1e-8;
const MAX_TOLERANCE: f64 = 0.5;
/// Default run budget of an adaptive solver (raised to what its initial partition needs).
const DEFAULT_ADAPTIVE_RUNS: u64 = 20_000;
/// Points of a stability scan over each parameter's range when the spec gives none, and the range allowed.
const DEFAULT_STABILITY_POINTS: u64 = 241;
const MIN_STABILITY_POINTS: u64 = 2;
const MAX_STABILITY_POINTS: u64 = 100_001;
/// How many standard deviations either side of a normal's mean a stability scan covers by default, and at
/// most.
const DEFAULT_STABILITY_SIGMAS: f64 = 6.0;
const MAX_STABILITY_SIGMAS: f64 = 10.0;
/// The methods, as messages list them.
const METHODS: &str = "pc, mc, collocation, adaptive or stability";

/// What a solver's check needs of the rest of the job.
struct Job<'a> {
    limits: &'a Limits,
    /// The standard germ of each uncertain parameter (never empty).
    germs: &'a [Distribution],
    /// Time steps of the job's grid.
    steps: u64,
}

impl Job<'_> {
    /// Germs, as the limits count them.
    fn dim(&self) -> u32 {
        self.germs.len().max(1) as u32
    }
}

/// A valid solver and the sample-steps it costs.
struct Checked {
    spec: SolverSpec,
    sample_steps: u64,
}

impl Checked {
    /// A solver outside the sample-step budget.
    fn free(spec: SolverSpec) -> Checked {
        Checked { spec, sample_steps: 0 }
    }
}

/// One solver's fields: its object, its path, and the label it gave (if any).
struct Item<'v> {
    value: &'v Value,
    map: &'v Map<String, Value>,
    path: String,
    label: Option<String>,
}

/// The valid entries of `solvers`, with a problem for each invalid one and for a job over the sample-step
/// budget. `germs` are the job's standard germs (never empty), `steps` its time steps.
pub(super) fn validate_solvers(
    c: &mut Checker,
    root: &Map<String, Value>,
    limits: &Limits,
    germs: &[Distribution],
    steps: u64,
) -> Vec<SolverSpec> {
    let job = Job { limits, germs, steps };
    let mut out = Vec::new();
    let Some(v) = root.get("solvers") else {
        c.error("solvers", "is required: a list of solvers (pc, mc, collocation, adaptive, stability)");
        return out;
    };
    let Some(items) = v.as_array() else {
        c.error("solvers", format!("must be an array, not {}", kind(v)));
        return out;
    };
    if items.is_empty() {
        c.error("solvers", "must list at least one solver");
    }
    if items.len() > limits.max_solvers {
        c.error("solvers", format!("{} solvers exceed the limit of {} (max_solvers)", items.len(), limits.max_solvers));
    }
    let mut labels = HashSet::new();
    let mut sample_steps: u64 = 0;
    for (i, value) in items.iter().enumerate() {
        let path = format!("solvers[{i}]");
        let Some(map) = value.as_object() else {
            c.error(&path, format!("must be an object, not {}", kind(value)));
            continue;
        };
        let label = c.string(map, &path, "label").map(str::to_owned);
        if let Some(l) = &label {
            if l.is_empty() || l.chars().count() > MAX_LABEL_CHARS {
                c.error(join(&path, "label"), format!("must be 1 to {MAX_LABEL_CHARS} characters"));
            }
        }
        let item = Item { value, map, path, label };
        let checked = match map.get("method").and_then(Value::as_str) {
            Some("pc") => pc(c, &item, &job),
            Some("mc") => mc(c, &item, &job),
            Some("collocation") => collocation(c, &item, &job),
            Some("adaptive") => adaptive(c, &item, &job),
            Some("stability") => stability(c, &item),
            Some(other) => {
                c.error(join(&item.path, "method"), format!("unknown method {other:?}; expected {METHODS}"));
                None
            }
            None => {
                c.error(join(&item.path, "method"), format!("is required: {METHODS}"));
                None
            }
        };
        if let Some(Checked { spec, sample_steps: cost }) = checked {
            sample_steps = sample_steps.saturating_add(cost);
            if !labels.insert(spec.label().to_string()) {
                c.error(join(&item.path, "label"), format!("label {:?} is used by another solver", spec.label()));
            }
            out.push(spec);
        }
    }
    if sample_steps > limits.max_sample_steps {
        c.error("solvers", format!(
            "the job's Monte Carlo and collocation runs need {sample_steps} sample-steps, over the limit of {} (max_sample_steps)",
            limits.max_sample_steps));
    }
    out
}

/// A surrogate solver's own `draws` and `seed` (each None when left out), or None when either is invalid.
fn surrogate_draws(c: &mut Checker, item: &Item) -> Option<(Option<u64>, Option<u64>)> {
    let (map, path) = (item.map, item.path.as_str());
    let mut valid = true;
    let mut optional = |c: &mut Checker, key: &str, min: u64, max: u64| {
        let value = c.whole(map, path, key, min, max);
        valid &= value.is_some() || !map.contains_key(key);
        value
    };
    let draws = optional(c, "draws", MIN_DRAWS, MAX_DRAWS);
    let seed = optional(c, "seed", 0, u64::MAX);
    valid.then_some((draws, seed))
}

/// Records "is required" for `key` when the solver lacks it.
fn require(c: &mut Checker, item: &Item, key: &str) {
    if !item.map.contains_key(key) {
        c.error(join(&item.path, key), "is required");
    }
}

/// `pc`: a required `order` whose Galerkin system stays within `max_galerkin_size`.
fn pc(c: &mut Checker, item: &Item, job: &Job) -> Option<Checked> {
    let (map, path) = (item.map, item.path.as_str());
    c.object(item.value, path, &["method", "label", "order", "draws", "seed"]);
    require(c, item, "order");
    let own = surrogate_draws(c, item);
    let order = c.whole(map, path, "order", 0, job.limits.max_pc_order as u64)?;
    let (draws, seed) = own?;
    let dim = job.dim();
    let size = Basis::size(dim as usize, order as usize).saturating_mul(GALERKIN_UNKNOWNS_PER_TERM);
    if size > job.limits.max_galerkin_size as u128 {
        c.error(join(path, "order"), format!(
            "order {order} in {dim} germs gives a Galerkin system of {size} unknowns, over the limit of {} (max_galerkin_size)",
            job.limits.max_galerkin_size));
        return None;
    }
    let order = order as u32;
    let label = item.label.clone().unwrap_or(format!("pc-{order}"));
    Some(Checked::free(SolverSpec::Pc { order, label, draws, seed }))
}

/// `mc`: required `samples` within `max_samples`, an optional `seed`, an optional `sampling` with its
/// `replicates` (a design's samples split evenly into them).
fn mc(c: &mut Checker, item: &Item, job: &Job) -> Option<Checked> {
    let (map, path) = (item.map, item.path.as_str());
    c.object(
        item.value,
        path,
        &["method", "label", "samples", "seed", "sampling", "replicates", "sensitivity_runs", "draws"],
    );
    require(c, item, "samples");
    if map.contains_key("draws") {
        c.error(
            join(path, "draws"),
            "mc takes no draws: its QoI distributions come from its samples (draws applies to pc, collocation and adaptive)",
        );
    }
    let samples = c.whole(map, path, "samples", MIN_MC_SAMPLES, job.limits.max_samples);
    let seed = if map.contains_key("seed") { c.whole(map, path, "seed", 0, u64::MAX) } else { Some(DEFAULT_MC_SEED) };
    let sampling = match c.string(map, path, "sampling") {
        None if !map.contains_key("sampling") => Some(SamplingSpec::Random),
        None => None,
        Some("random") => Some(SamplingSpec::Random),
        Some("lhs") => Some(SamplingSpec::Lhs),
        Some("sobol") => Some(SamplingSpec::Sobol),
        Some(other) => {
            c.error(join(path, "sampling"), format!("unknown sampling {other:?}; expected random, lhs or sobol"));
            None
        }
    };
    let (samples, seed, sampling) = (samples?, seed?, sampling?);
    let replicates = mc_replicates(c, item, job, samples, sampling)?;
    let label = item.label.clone().unwrap_or(format!("mc-{samples}"));
    Some(Checked {
        spec: SolverSpec::Mc { samples, seed, label, sampling, replicates, sensitivity_runs: None },
        sample_steps: samples.saturating_mul(job.steps),
    })
}

/// The `replicates` of an `lhs` or `sobol` solver (the default when left out), None for `random` (which
/// refuses them); None when they or the design do not fit.
fn mc_replicates(c: &mut Checker, item: &Item, job: &Job, samples: u64, sampling: SamplingSpec) -> Option<Option<u64>> {
    let (map, path) = (item.map, item.path.as_str());
    if sampling.is_random() {
        if map.contains_key("replicates") {
            c.error(
                join(path, "replicates"),
                "applies to lhs and sobol sampling only: random samples are independent, so their standard errors \
                 need no replicates",
            );
            return None;
        }
        return Some(None);
    }
    let replicates = if map.contains_key("replicates") {
        c.whole(map, path, "replicates", 2, job.limits.max_samples)?
    } else {
        crate::uq::replicated::DEFAULT_REPLICATES
    };
    if let Err(why) = crate::uq::replicated::check_sizes(samples, replicates) {
        let key = if map.contains_key("replicates") { "replicates" } else { "samples" };
        c.error(join(path, key), format!("{why}: {} sampling runs in equal replicates", sampling.sampling().name()));
        return None;
    }
    let germs = job.germs.len();
    if sampling == SamplingSpec::Sobol && germs > crate::uq::designs::SOBOL_MAX_DIMENSION {
        c.error(
            join(path, "sampling"),
            format!(
                "sobol points are defined here for at most {} germs; the job has {germs}",
                crate::uq::designs::SOBOL_MAX_DIMENSION
            ),
        );
        return None;
    }
    Some(Some(replicates))
}

/// `collocation`: required `nodes` per germ, whose tensor rule stays within `max_collocation_runs`.
fn collocation(c: &mut Checker, item: &Item, job: &Job) -> Option<Checked> {
    let (map, path) = (item.map, item.path.as_str());
    c.object(item.value, path, &["method", "label", "nodes", "draws", "seed"]);
    require(c, item, "nodes");
    let own = surrogate_draws(c, item);
    let nodes = c.whole(map, path, "nodes", 1, MAX_COLLOCATION_NODES)?;
    let dim = job.dim();
    let runs = (nodes as u128).pow(dim);
    if runs > job.limits.max_collocation_runs as u128 {
        c.error(
            join(path, "nodes"),
            format!(
                "{nodes} nodes in each of {dim} germs make {runs} runs, over the limit of {} (max_collocation_runs)",
                job.limits.max_collocation_runs
            ),
        );
        return None;
    }
    let (draws, seed) = own?;
    let nodes = nodes as u32;
    let label = item.label.clone().unwrap_or(format!("collocation-{nodes}"));
    let sample_steps = (COLLOCATION_RULES * runs as u64).saturating_mul(job.steps);
    Some(Checked { spec: SolverSpec::Collocation { nodes, label, draws, seed }, sample_steps })
}

/// `adaptive`: an optional `tolerance` and an optional `max_runs` budget, which must cover the initial
/// partition's runs; the budget is what it may cost.
fn adaptive(c: &mut Checker, item: &Item, job: &Job) -> Option<Checked> {
    let (map, path) = (item.map, item.path.as_str());
    let max_collocation_runs = job.limits.max_collocation_runs;
    c.object(item.value, path, &["method", "label", "tolerance", "max_runs", "draws", "seed"]);
    let own = surrogate_draws(c, item);
    let tolerance =
        if map.contains_key("tolerance") { c.number(map, path, "tolerance") } else { Some(DEFAULT_TOLERANCE) };
    let tolerance = tolerance.filter(|&t| {
        let ok = (MIN_TOLERANCE..=MAX_TOLERANCE).contains(&t);
        if !ok {
            c.error(join(path, "tolerance"), format!("must be from {MIN_TOLERANCE:e} to {MAX_TOLERANCE}; got {t}"));
        }
        ok
    });
    let least = crate::uq::adaptive::initial_runs(job.germs);
    let max_runs = if map.contains_key("max_runs") {
        c.whole(map, path, "max_runs", 1, max_collocation_runs)
    } else {
        Some(DEFAULT_ADAPTIVE_RUNS.clamp(least.min(max_collocation_runs), max_collocation_runs))
    };
    let germs = job.germs.len();
    let max_runs = max_runs.filter(|&r| {
        let ok = r >= least;
        if !ok {
            c.error(
                join(path, "max_runs"),
                format!("must be at least {least}: the initial partition in {germs} germs needs that many runs"),
            );
        }
        ok
    });
    if least > max_collocation_runs {
        c.error(join(path, "method"), format!(
            "adaptive collocation in {germs} germs needs {least} runs to start, over the limit of {max_collocation_runs} (max_collocation_runs)"));
    }
    let (tolerance, max_runs, (draws, seed)) = (tolerance?, max_runs?, own?);
    let label = item.label.clone().unwrap_or(format!("adaptive-{tolerance:e}"));
    Some(Checked {
        spec: SolverSpec::Adaptive { tolerance, max_runs, label, draws, seed },
        sample_steps: max_runs.saturating_mul(job.steps),
    })
}

/// `stability`: an optional `scheme` (exact or newmark), `points` and `sigmas`; it runs no sample.
fn stability(c: &mut Checker, item: &Item) -> Option<Checked> {
    let (map, path) = (item.map, item.path.as_str());
    c.object(item.value, path, &["method", "label", "points", "sigmas", "scheme"]);
    let scheme = match c.string(map, path, "scheme") {
        None | Some("exact") => Some(StabilityScheme::Exact),
        Some("newmark") => Some(StabilityScheme::Newmark),
        Some(other) => {
            c.error(join(path, "scheme"), format!("unknown scheme {other:?}; expected exact or newmark"));
            None
        }
    };
    let points = if map.contains_key("points") {
        c.whole(map, path, "points", MIN_STABILITY_POINTS, MAX_STABILITY_POINTS)
    } else {
        Some(DEFAULT_STABILITY_POINTS)
    };
    let sigmas =
        if map.contains_key("sigmas") { c.number(map, path, "sigmas") } else { Some(DEFAULT_STABILITY_SIGMAS) };
    let sigmas = sigmas.filter(|&x| {
        let ok = x > 0.0 && x <= MAX_STABILITY_SIGMAS;
        if !ok {
            c.error(
                join(path, "sigmas"),
                format!("must be greater than 0 and at most {MAX_STABILITY_SIGMAS}; got {x}"),
            );
        }
        ok
    });
    let (points, sigmas, scheme) = (points?, sigmas?, scheme?);
    let label = item.label.clone().unwrap_or("stability".to_string());
    Some(Checked::free(SolverSpec::Stability { points: points as u32, sigmas, scheme, label }))
}
