//! Validation of a job spec from raw JSON, collecting every problem with its path (serde stops at the first).

use serde::Serialize;
use serde_json::{Map, Value};
use std::collections::{BTreeMap, HashSet};

use super::spec::{DistributionSpec, JobSpec, Limits, SolverSpec, StabilityScheme, TimeSpec, UncertainSpec};
use crate::model::{Parameter, ParameterSet, TimeGrid, Variability, COORDINATES};
use crate::uq::basis::Basis;

/// One problem with a spec: where (`solvers[0].order`) and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, utoipa::ToSchema)]
pub struct FieldError {
    /// JSON path of the offending field; empty for the whole document.
    pub path: String,
    /// What is wrong with it.
    pub message: String,
}

/// The presets a spec may name.
pub const PRESETS: &[&str] = &["guerine2015"];

/// How far (in standard deviations) a normal distribution must stay inside its parameter's domain.
const NORMAL_DOMAIN_SIGMAS: f64 = 5.0;

/// Parses and validates a spec from JSON bytes.
pub fn parse_spec(body: &[u8], limits: &Limits) -> Result<JobSpec, Vec<FieldError>> {
    let value: Value = serde_json::from_slice(body)
        .map_err(|e| vec![FieldError { path: String::new(), message: format!("the body is not valid JSON: {e}") }])?;
    validate_value(&value, limits)
}

struct Checker {
    errors: Vec<FieldError>,
}

impl Checker {
    fn error(&mut self, path: impl Into<String>, message: impl Into<String>) {
        self.errors.push(FieldError { path: path.into(), message: message.into() });
    }

    fn object<'v>(&mut self, value: &'v Value, path: &str, known: &[&str]) -> Option<&'v Map<String, Value>> {
        let Some(map) = value.as_object() else {
            self.error(path, format!("must be an object, not {}", kind(value)));
            return None;
        };
        for key in map.keys() {
            if !known.contains(&key.as_str()) {
                self.error(join(path, key), format!("unknown field; expected one of: {}", known.join(", ")));
            }
        }
        Some(map)
    }

    fn number(&mut self, map: &Map<String, Value>, path: &str, key: &str) -> Option<f64> {
        match map.get(key) {
            None => {
                self.error(join(path, key), "is required");
                None
            }
            Some(v) => match v.as_f64() {
                Some(x) if x.is_finite() => Some(x),
                _ => {
                    self.error(join(path, key), format!("must be a finite number, not {}", kind(v)));
                    None
                }
            },
        }
    }

    fn whole(&mut self, map: &Map<String, Value>, path: &str, key: &str, min: u64, max: u64) -> Option<u64> {
        let v = map.get(key)?;
        let p = join(path, key);
        let Some(x) = v
            .as_u64()
            .or_else(|| v.as_f64().filter(|f| f.fract() == 0.0 && *f >= 0.0 && *f < 1.8e19).map(|f| f as u64))
        else {
            self.error(p, format!("must be a whole number from {min} to {max}, not {}", kind(v)));
            return None;
        };
        if x < min || x > max {
            self.error(p, format!("must be from {min} to {max}; got {x}"));
            return None;
        }
        Some(x)
    }

    fn string<'v>(&mut self, map: &'v Map<String, Value>, path: &str, key: &str) -> Option<&'v str> {
        let v = map.get(key)?;
        match v.as_str() {
            Some(s) => Some(s),
            None => {
                self.error(join(path, key), format!("must be a string, not {}", kind(v)));
                None
            }
        }
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Validates a parsed JSON document as a job spec and normalises it (defaults filled in, labels given).
pub fn validate_value(value: &Value, limits: &Limits) -> Result<JobSpec, Vec<FieldError>> {
    let mut c = Checker { errors: Vec::new() };
    let Some(root) = c.object(value, "", &["name", "preset", "model", "time", "uncertain", "solvers", "outputs"])
    else {
        return Err(c.errors);
    };

    let name = c.string(root, "", "name").map(str::to_owned);
    if let Some(n) = &name {
        if n.chars().count() > 200 {
            c.error("name", "must be at most 200 characters");
        }
    }
    let preset = c.string(root, "", "preset").unwrap_or("guerine2015").to_owned();
    if root.contains_key("preset") && !PRESETS.contains(&preset.as_str()) {
        c.error("preset", format!("unknown preset {preset:?}; known: {}", PRESETS.join(", ")));
    }
    let mut params = ParameterSet::guerine2015();

    let mut model = BTreeMap::new();
    if let Some(m) = root.get("model") {
        if let Some(map) = m.as_object() {
            for (key, v) in map {
                let path = format!("model.{key}");
                let Some(p) = Parameter::from_name(key) else {
                    c.error(path, "unknown model parameter; see GET /v1/presets/guerine2015 for the names");
                    continue;
                };
                match v.as_f64() {
                    Some(x) => match p.check(x) {
                        Ok(()) => {
                            params.set(p, x);
                            model.insert(key.clone(), x);
                        }
                        Err(why) => c.error(path, format!("{why} ({})", p.unit())),
                    },
                    None => c.error(path, format!("must be a number, not {}", kind(v))),
                }
            }
        } else {
            c.error("model", format!("must be an object, not {}", kind(m)));
        }
    }

    let grid = TimeGrid::GUERINE2015;
    let mut time = TimeSpec { mesh_periods: grid.mesh_periods, steps_per_period: grid.steps_per_period };
    if let Some(t) = root.get("time") {
        if let Some(map) = c.object(t, "time", &["mesh_periods", "steps_per_period"]) {
            if let Some(x) = c.whole(map, "time", "mesh_periods", 1, 1_000_000) {
                time.mesh_periods = x as u32;
            }
            if let Some(x) = c.whole(map, "time", "steps_per_period", 2, 1_000_000) {
                time.steps_per_period = x as u32;
            }
        }
    }
    let steps = time.mesh_periods as u64 * time.steps_per_period as u64;
    if steps > limits.max_steps {
        c.error("time", format!("{steps} steps exceed the limit of {} (max_steps)", limits.max_steps));
    }

    let uncertain = validate_uncertain(&mut c, root, &params, limits);
    let outputs = validate_outputs(&mut c, root);
    let kinds: Vec<bool> =
        uncertain.iter().map(|u| matches!(u.distribution, DistributionSpec::Normal { .. })).collect();
    let kinds = if kinds.is_empty() { vec![true] } else { kinds };
    let solvers = validate_solvers(&mut c, root, limits, &kinds, steps);

    if c.errors.is_empty() {
        Ok(JobSpec { name, preset, model, time, uncertain, solvers, outputs })
    } else {
        Err(c.errors)
    }
}

fn validate_uncertain(
    c: &mut Checker,
    root: &Map<String, Value>,
    params: &ParameterSet,
    limits: &Limits,
) -> Vec<UncertainSpec> {
    let mut out = Vec::new();
    let Some(list) = root.get("uncertain") else {
        c.error("uncertain", "is required: a list of { parameter, distribution }");
        return out;
    };
    let Some(items) = list.as_array() else {
        c.error("uncertain", format!("must be an array, not {}", kind(list)));
        return out;
    };
    if items.is_empty() {
        c.error("uncertain", "must name at least one uncertain parameter");
    }
    if items.len() > limits.max_uncertain {
        c.error(
            "uncertain",
            format!("{} parameters exceed the limit of {} (max_uncertain)", items.len(), limits.max_uncertain),
        );
    }
    let mut seen = HashSet::new();
    for (i, item) in items.iter().enumerate() {
        let path = format!("uncertain[{i}]");
        let Some(map) = c.object(item, &path, &["parameter", "distribution"]) else { continue };
        let param = match map.get("parameter").map(|v| v.as_str()) {
            None => {
                c.error(join(&path, "parameter"), "is required");
                None
            }
            Some(None) => {
                c.error(join(&path, "parameter"), "must be a string");
                None
            }
            Some(Some(name)) => match Parameter::from_name(name) {
                None => {
                    c.error(join(&path, "parameter"), format!("unknown parameter {name:?}"));
                    None
                }
                Some(p) => match p.variability() {
                    Variability::Fixed(why) => {
                        c.error(join(&path, "parameter"), format!("{name} cannot be uncertain: {why}"));
                        None
                    }
                    Variability::Uncertain { .. } => {
                        if !seen.insert(p) {
                            c.error(join(&path, "parameter"), format!("{name} is listed twice"));
                        }
                        Some(p)
                    }
                },
            },
        };
        let dpath = join(&path, "distribution");
        let Some(dv) = map.get("distribution") else {
            c.error(dpath, "is required");
            continue;
        };
        let Some(dmap) = dv.as_object() else {
            c.error(dpath, format!("must be an object, not {}", kind(dv)));
            continue;
        };
        let dist = match dmap.get("kind").and_then(Value::as_str) {
            Some("normal") => {
                c.object(dv, &dpath, &["kind", "mean", "std"]);
                let (mean, std) = (c.number(dmap, &dpath, "mean"), c.number(dmap, &dpath, "std"));
                match (mean, std) {
                    (Some(_), Some(s)) if s <= 0.0 => {
                        c.error(join(&dpath, "std"), "must be greater than 0");
                        None
                    }
                    (Some(m), Some(s)) => Some(DistributionSpec::Normal { mean: m, std: s }),
                    _ => None,
                }
            }
            Some("uniform") => {
                c.object(dv, &dpath, &["kind", "low", "high"]);
                let (low, high) = (c.number(dmap, &dpath, "low"), c.number(dmap, &dpath, "high"));
                match (low, high) {
                    (Some(l), Some(h)) if l >= h => {
                        c.error(join(&dpath, "high"), format!("must be greater than low ({l})"));
                        None
                    }
                    (Some(l), Some(h)) => Some(DistributionSpec::Uniform { low: l, high: h }),
                    _ => None,
                }
            }
            Some(other) => {
                c.error(join(&dpath, "kind"), format!("unknown distribution {other:?}; expected normal or uniform"));
                None
            }
            None => {
                c.error(join(&dpath, "kind"), "is required: normal or uniform");
                None
            }
        };
        if let (Some(p), Some(d)) = (param, dist) {
            let (lo, hi, what) = match d {
                DistributionSpec::Normal { mean, std } => (
                    mean - NORMAL_DOMAIN_SIGMAS * std,
                    mean + NORMAL_DOMAIN_SIGMAS * std,
                    format!("mean +/- {NORMAL_DOMAIN_SIGMAS} std"),
                ),
                DistributionSpec::Uniform { low, high } => (low, high, "low and high".to_string()),
            };
            for x in [lo, hi] {
                if let Err(why) = p.check(x) {
                    c.error(&dpath, format!("{what} must stay in {}'s domain, but {x} {why}", p.name()));
                    break;
                }
            }
            let _ = params;
            out.push(UncertainSpec { parameter: p.name().to_string(), distribution: d });
        }
    }
    out
}

fn validate_outputs(c: &mut Checker, root: &Map<String, Value>) -> Vec<String> {
    let all: Vec<String> = COORDINATES.iter().map(|s| s.to_string()).collect();
    let Some(v) = root.get("outputs") else { return all };
    let Some(items) = v.as_array() else {
        c.error("outputs", format!("must be an array of coordinate names, not {}", kind(v)));
        return all;
    };
    if items.is_empty() {
        c.error("outputs", "must name at least one coordinate");
    }
    let mut out = Vec::new();
    for (i, item) in items.iter().enumerate() {
        match item.as_str() {
            Some(name) if COORDINATES.contains(&name) => {
                if out.iter().any(|o| o == name) {
                    c.error(format!("outputs[{i}]"), format!("{name} is listed twice"));
                } else {
                    out.push(name.to_string());
                }
            }
            Some(name) => c.error(
                format!("outputs[{i}]"),
                format!("unknown coordinate {name:?}; expected one of {}", COORDINATES.join(", ")),
            ),
            None => c.error(format!("outputs[{i}]"), format!("must be a string, not {}", kind(item))),
        }
    }
    // Report in the order of Q, whatever order they were asked in.
    out.sort_by_key(|o| COORDINATES.iter().position(|c| c == o));
    out
}

/// Default run budget of an adaptive solver.
const DEFAULT_ADAPTIVE_RUNS: u64 = 20_000;

/// Runs the adaptive solver's initial partition needs for these germ kinds (normal: true).
fn adaptive_least_runs(kinds: &[bool]) -> u64 {
    let inputs: Vec<crate::uq::Distribution> = kinds
        .iter()
        .map(|&normal| {
            if normal {
                crate::uq::Distribution::Normal { mean: 0.0, std: 1.0 }
            } else {
                crate::uq::Distribution::Uniform { low: -1.0, high: 1.0 }
            }
        })
        .collect();
    crate::uq::adaptive::initial_runs(&inputs)
}

fn validate_solvers(
    c: &mut Checker,
    root: &Map<String, Value>,
    limits: &Limits,
    kinds: &[bool],
    steps: u64,
) -> Vec<SolverSpec> {
    let dimension = kinds.len();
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
    let dim = dimension.max(1) as u32;
    let mut labels = HashSet::new();
    let mut sample_steps: u64 = 0;
    for (i, item) in items.iter().enumerate() {
        let path = format!("solvers[{i}]");
        let Some(map) = item.as_object() else {
            c.error(&path, format!("must be an object, not {}", kind(item)));
            continue;
        };
        let method = map.get("method").and_then(Value::as_str);
        let label = c.string(map, &path, "label").map(str::to_owned);
        if let Some(l) = &label {
            if l.is_empty() || l.chars().count() > 64 {
                c.error(join(&path, "label"), "must be 1 to 64 characters");
            }
        }
        let spec = match method {
            Some("pc") => {
                c.object(item, &path, &["method", "label", "order"]);
                if !map.contains_key("order") {
                    c.error(join(&path, "order"), "is required");
                }
                c.whole(map, &path, "order", 0, limits.max_pc_order as u64).and_then(|order| {
                    let basis = Basis::size(dim as usize, order as usize);
                    let size = basis.saturating_mul(8);
                    if size > limits.max_galerkin_size as u128 {
                        c.error(join(&path, "order"), format!(
                            "order {order} in {dim} germs gives a Galerkin system of {size} unknowns, over the limit of {} (max_galerkin_size)",
                            limits.max_galerkin_size));
                        return None;
                    }
                    let order = order as u32;
                    Some(SolverSpec::Pc { order, label: label.clone().unwrap_or(format!("pc-{order}")) })
                })
            }
            Some("mc") => {
                c.object(item, &path, &["method", "label", "samples", "seed"]);
                if !map.contains_key("samples") {
                    c.error(join(&path, "samples"), "is required");
                }
                let samples = c.whole(map, &path, "samples", 2, limits.max_samples);
                let seed = if map.contains_key("seed") { c.whole(map, &path, "seed", 0, u64::MAX) } else { Some(0) };
                match (samples, seed) {
                    (Some(samples), Some(seed)) => {
                        sample_steps = sample_steps.saturating_add(samples.saturating_mul(steps));
                        Some(SolverSpec::Mc { samples, seed, label: label.clone().unwrap_or(format!("mc-{samples}")) })
                    }
                    _ => None,
                }
            }
            Some("collocation") => {
                c.object(item, &path, &["method", "label", "nodes"]);
                if !map.contains_key("nodes") {
                    c.error(join(&path, "nodes"), "is required");
                }
                c.whole(map, &path, "nodes", 1, 4096).and_then(|nodes| {
                    let runs = (nodes as u128).pow(dim);
                    if runs > limits.max_collocation_runs as u128 {
                        c.error(join(&path, "nodes"), format!(
                            "{nodes} nodes in each of {dim} germs make {runs} runs, over the limit of {} (max_collocation_runs)",
                            limits.max_collocation_runs));
                        return None;
                    }
                    sample_steps = sample_steps.saturating_add((2 * runs as u64).saturating_mul(steps));
                    let nodes = nodes as u32;
                    Some(SolverSpec::Collocation { nodes, label: label.clone().unwrap_or(format!("collocation-{nodes}")) })
                })
            }
            Some("adaptive") => {
                c.object(item, &path, &["method", "label", "tolerance", "max_runs"]);
                let tolerance =
                    if map.contains_key("tolerance") { c.number(map, &path, "tolerance") } else { Some(1e-3) };
                let tolerance = tolerance.filter(|&t| {
                    let ok = (1e-8..=0.5).contains(&t);
                    if !ok {
                        c.error(join(&path, "tolerance"), format!("must be from 1e-8 to 0.5; got {t}"));
                    }
                    ok
                });
                let least = adaptive_least_runs(kinds);
                let max_runs = if map.contains_key("max_runs") {
                    c.whole(map, &path, "max_runs", 1, limits.max_collocation_runs)
                } else {
                    Some(
                        DEFAULT_ADAPTIVE_RUNS
                            .clamp(least.min(limits.max_collocation_runs), limits.max_collocation_runs),
                    )
                };
                let max_runs = max_runs.filter(|&r| {
                    let ok = r >= least;
                    if !ok {
                        c.error(
                            join(&path, "max_runs"),
                            format!(
                                "must be at least {least}: the initial partition in {} germs needs that many runs",
                                kinds.len()
                            ),
                        );
                    }
                    ok
                });
                if least > limits.max_collocation_runs {
                    c.error(join(&path, "method"), format!(
                        "adaptive collocation in {} germs needs {least} runs to start, over the limit of {} (max_collocation_runs)",
                        kinds.len(), limits.max_collocation_runs));
                }
                match (tolerance, max_runs) {
                    (Some(tolerance), Some(max_runs)) => {
                        sample_steps = sample_steps.saturating_add(max_runs.saturating_mul(steps));
                        Some(SolverSpec::Adaptive {
                            tolerance,
                            max_runs,
                            label: label.clone().unwrap_or(format!("adaptive-{tolerance:e}")),
                        })
                    }
                    _ => None,
                }
            }
            Some("stability") => {
                c.object(item, &path, &["method", "label", "points", "sigmas", "scheme"]);
                let scheme = match c.string(map, &path, "scheme") {
                    None | Some("exact") => Some(StabilityScheme::Exact),
                    Some("newmark") => Some(StabilityScheme::Newmark),
                    Some(other) => {
                        c.error(join(&path, "scheme"), format!("unknown scheme {other:?}; expected exact or newmark"));
                        None
                    }
                };
                let points =
                    if map.contains_key("points") { c.whole(map, &path, "points", 2, 100_001) } else { Some(241) };
                let sigmas = if map.contains_key("sigmas") { c.number(map, &path, "sigmas") } else { Some(6.0) };
                let sigmas = sigmas.filter(|&x| {
                    let ok = x > 0.0 && x <= 10.0;
                    if !ok {
                        c.error(join(&path, "sigmas"), format!("must be greater than 0 and at most 10; got {x}"));
                    }
                    ok
                });
                match (points, sigmas, scheme) {
                    (Some(points), Some(sigmas), Some(scheme)) => Some(SolverSpec::Stability {
                        points: points as u32,
                        sigmas,
                        scheme,
                        label: label.clone().unwrap_or("stability".to_string()),
                    }),
                    _ => None,
                }
            }
            Some(other) => {
                c.error(
                    join(&path, "method"),
                    format!("unknown method {other:?}; expected pc, mc, collocation, adaptive or stability"),
                );
                None
            }
            None => {
                c.error(join(&path, "method"), "is required: pc, mc, collocation, adaptive or stability");
                None
            }
        };
        if let Some(s) = spec {
            if !labels.insert(s.label().to_string()) {
                c.error(join(&path, "label"), format!("label {:?} is used by another solver", s.label()));
            }
            out.push(s);
        }
    }
    if sample_steps > limits.max_sample_steps {
        c.error("solvers", format!(
            "the job's Monte Carlo and collocation runs need {sample_steps} sample-steps, over the limit of {} (max_sample_steps)",
            limits.max_sample_steps));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn errors(v: Value) -> Vec<FieldError> {
        validate_value(&v, &Limits::default()).unwrap_err()
    }

    #[test]
    fn shared_examples_are_accepted() {
        for name in [
            "paper-sigma02",
            "paper-sigma05",
            "paper-sigma10",
            "quick",
            "two-parameters",
            "adaptive-sigma10",
            "stability-undamped",
        ] {
            let path = format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"));
            let body = std::fs::read(&path).unwrap();
            let spec = parse_spec(&body, &Limits::default()).unwrap_or_else(|e| panic!("{name}: {e:?}"));
            assert!(!spec.solvers.is_empty());
        }
    }

    #[test]
    fn defaults_are_filled_in() {
        let spec = validate_value(&json!({
            "uncertain": [{ "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.1 } }],
            "solvers": [{ "method": "pc", "order": 8 }, { "method": "mc", "samples": 1000, "seed": 4 }, { "method": "collocation", "nodes": 32 }]
        }), &Limits::default()).unwrap();
        assert_eq!(spec.preset, "guerine2015");
        assert_eq!(spec.time, TimeSpec { mesh_periods: 100, steps_per_period: 100 });
        assert_eq!(spec.outputs.len(), 8);
        let labels: Vec<_> = spec.solvers.iter().map(|s| s.label().to_string()).collect();
        assert_eq!(labels, ["pc-8", "mc-1000", "collocation-32"]);
    }

    #[test]
    fn every_problem_is_listed_with_its_path() {
        let e = errors(json!({
            "colour": "red",
            "model": { "density": -1, "warp_factor": 9 },
            "uncertain": [{ "parameter": "teeth_pinion", "distribution": { "kind": "normal", "mean": 40, "std": 1 } },
                          { "parameter": "wheel_radius", "distribution": { "kind": "uniform", "low": 1.2, "high": 0.8 } }],
            "solvers": [{ "method": "pc", "order": 99 }, { "method": "mc", "samples": 0 }, { "method": "magic" }],
            "outputs": ["x1", "z9"]
        }));
        let paths: Vec<&str> = e.iter().map(|f| f.path.as_str()).collect();
        for expected in [
            "colour",
            "model.density",
            "model.warp_factor",
            "uncertain[0].parameter",
            "uncertain[1].distribution.high",
            "solvers[0].order",
            "solvers[1].samples",
            "solvers[2].method",
            "outputs[1]",
        ] {
            assert!(paths.contains(&expected), "{expected} missing from {paths:?}");
        }
    }

    #[test]
    fn adaptive_and_stability_get_defaults_and_their_problems_are_listed() {
        let spec = validate_value(&json!({
            "uncertain": [{ "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.1 } }],
            "solvers": [{ "method": "adaptive" }, { "method": "adaptive", "tolerance": 1e-4, "max_runs": 5000 },
                        { "method": "stability" }, { "method": "stability", "points": 101, "sigmas": 4, "scheme": "newmark", "label": "nm" }]
        }), &Limits::default()).unwrap();
        let labels: Vec<_> = spec.solvers.iter().map(|s| s.label().to_string()).collect();
        assert_eq!(labels, ["adaptive-1e-3", "adaptive-1e-4", "stability", "nm"]);
        assert_eq!(
            spec.solvers[0],
            SolverSpec::Adaptive { tolerance: 1e-3, max_runs: 20_000, label: "adaptive-1e-3".into() }
        );
        assert_eq!(
            spec.solvers[3],
            SolverSpec::Stability { points: 101, sigmas: 4.0, scheme: StabilityScheme::Newmark, label: "nm".into() }
        );
        let e = errors(json!({
            "uncertain": [{ "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.1 } }],
            "solvers": [{ "method": "adaptive", "tolerance": 0 }, { "method": "adaptive", "max_runs": 100, "label": "b" },
                        { "method": "adaptive", "tolerance": 1e-3, "nodes": 3, "label": "c" },
                        { "method": "stability", "points": 1, "sigmas": 20, "scheme": "rk4" }]
        }));
        let paths: Vec<&str> = e.iter().map(|f| f.path.as_str()).collect();
        for expected in [
            "solvers[0].tolerance",
            "solvers[1].max_runs",
            "solvers[2].nodes",
            "solvers[3].points",
            "solvers[3].sigmas",
            "solvers[3].scheme",
        ] {
            assert!(paths.contains(&expected), "{expected} missing from {paths:?}");
        }
    }

    #[test]
    fn oversized_jobs_name_the_limit() {
        let e = errors(json!({
            "uncertain": [{ "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.1 } }],
            "solvers": [{ "method": "mc", "samples": 9000000 }, { "method": "mc", "samples": 9000000, "label": "again" }]
        }));
        assert!(e.iter().any(|f| f.message.contains("max_sample_steps")), "{e:?}");
    }

    #[test]
    fn duplicate_labels_and_wide_normals_are_refused() {
        let e = errors(json!({
            "uncertain": [{ "parameter": "mesh_stiffness_mean", "distribution": { "kind": "normal", "mean": 2e8, "std": 1e8 } }],
            "solvers": [{ "method": "pc", "order": 2 }, { "method": "pc", "order": 2 }]
        }));
        assert!(e.iter().any(|f| f.path == "solvers[1].label"), "{e:?}");
        assert!(e.iter().any(|f| f.path == "uncertain[0].distribution"), "{e:?}");
    }
}
