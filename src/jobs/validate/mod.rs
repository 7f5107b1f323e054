//! Validation of a job spec from raw JSON, collecting every problem with its path (serde stops at the first).
//! Problems are listed in document order: the top-level fields, then `uncertain`, `outputs` and `solvers`
//! (their checks are in [`uncertain`] and [`solvers`]).

mod checker;
mod coupling;
mod distributions;
mod quantities;
mod solvers;
mod sweep;
mod uncertain;

use serde::Serialize;
use serde_json::{Map, Value};
use std::collections::BTreeMap;

use super::spec::{
    DistributionSpec, JobSpec, Limits, MeshContactSpec, ModelSpec, TimeSpec, DEFAULT_BACKLASH, MAX_BACKLASH,
};
use crate::model::{Parameter, TimeGrid, OUTPUTS};
use crate::uq::Distribution;
pub(crate) use checker::kind;
use checker::Checker;

/// One problem with a spec: where (`solvers[0].order`) and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, utoipa::ToSchema)]
pub struct FieldError {
    /// JSON path of the offending field; empty for the whole document.
    pub path: String,
    /// What is wrong with it.
    pub message: String,
}

/// The presets a spec may name; the first is the default.
pub const PRESETS: &[&str] = &["guerine2015"];

/// The top-level fields of a spec.
const FIELDS: &[&str] = &[
    "name",
    "preset",
    "model",
    "time",
    "uncertain",
    "solvers",
    "outputs",
    "quantities",
    "probabilities",
    "draws",
    "correlation",
    "sensitivity",
    "sweep",
];
/// Longest job name, in characters.
const MAX_NAME_CHARS: usize = 200;
/// Most mesh periods, and most steps in each (whatever `max_steps` allows in all).
const MAX_MESH_PERIODS: u64 = 1_000_000;
const MAX_STEPS_PER_PERIOD: u64 = 1_000_000;
/// Fewest steps per mesh period.
const MIN_STEPS_PER_PERIOD: u64 = 2;

/// Parses and validates a spec from JSON bytes.
pub fn parse_spec(body: &[u8], limits: &Limits) -> Result<JobSpec, Vec<FieldError>> {
    let value: Value = serde_json::from_slice(body)
        .map_err(|e| vec![FieldError { path: String::new(), message: format!("the body is not valid JSON: {e}") }])?;
    validate_value(&value, limits)
}

/// Validates a parsed JSON document as a job spec and normalises it (defaults filled in, labels given).
pub fn validate_value(value: &Value, limits: &Limits) -> Result<JobSpec, Vec<FieldError>> {
    let mut c = Checker { errors: Vec::new() };
    let Some(root) = c.object(value, "", FIELDS) else {
        return Err(c.errors);
    };

    let name = c.string(root, "", "name").map(str::to_owned);
    if let Some(n) = &name {
        if n.chars().count() > MAX_NAME_CHARS {
            c.error("name", format!("must be at most {MAX_NAME_CHARS} characters"));
        }
    }
    let preset = c.string(root, "", "preset").unwrap_or(PRESETS[0]).to_owned();
    if root.contains_key("preset") && !PRESETS.contains(&preset.as_str()) {
        c.error("preset", format!("unknown preset {preset:?}; known: {}", PRESETS.join(", ")));
    }
    let (model, time, steps) = validate_gear_fields(&mut c, root, limits);

    let uncertain = uncertain::validate_uncertain(&mut c, root, limits);
    let outputs = validate_outputs(&mut c, root);
    let mut germs: Vec<Distribution> = uncertain.iter().map(|u| standard_germ(&u.distribution)).collect();
    if germs.is_empty() {
        // The solver limits are still checked, as for one normal parameter.
        germs.push(standard_germ(&DistributionSpec::Normal { mean: 0.0, std: 1.0 }));
    }
    let sweep = sweep::validate_sweep(&mut c, root, &uncertain);
    // Every point of a sweep is a whole study: the sample-step budget counts them all.
    let points = sweep.as_ref().map_or(1, |s| s.swept_values().len() as u64);
    let mut solvers = solvers::validate_solvers(&mut c, root, limits, &germs, steps.saturating_mul(points));
    if model.mesh_contact == MeshContactSpec::Backlash {
        refuse_linear_only_solvers(&mut c, root);
    }
    let (correlation, sensitivity) =
        coupling::validate_coupling(&mut c, root, uncertain.len(), &mut solvers, steps, limits);
    let q = match &sweep {
        Some(_) => {
            sweep::check_compatible(&mut c, root, &solvers);
            quantities::validate_quantities(&mut c, &with_default_quantities(root), time.mesh_periods)
        }
        None => quantities::validate_quantities(&mut c, root, time.mesh_periods),
    };

    // A sweep keeps QoIs only: no series (it refused explicit outputs above).
    let outputs = if sweep.is_some() { Vec::new() } else { outputs };
    if c.errors.is_empty() {
        let (quantities, probabilities, draws) = (q.quantities, q.probabilities, q.draws);
        Ok(JobSpec {
            name,
            preset,
            model,
            time,
            uncertain,
            solvers,
            outputs,
            quantities,
            probabilities,
            draws,
            correlation,
            sensitivity,
            sweep,
        })
    } else {
        Err(c.errors)
    }
}

/// The document with a sweep's default quantities, `rms(dte)` and `dynamic_factor`, when it names none.
fn with_default_quantities(root: &Map<String, Value>) -> Map<String, Value> {
    let mut root = root.clone();
    if root.get("quantities").is_none_or(|q| q.as_array().is_some_and(Vec::is_empty)) {
        root.insert(
            "quantities".into(),
            serde_json::json!([{ "output": "dte", "statistic": "rms" }, { "output": "dynamic_factor" }]),
        );
    }
    root
}

/// Validates the gear of a document as a job spec's: its `model` overrides and its `time` grid (under
/// `max_steps`), any other field left to the caller. What the UM-Bridge model's `config` shares with a job.
pub fn validate_gear(root: &Map<String, Value>, limits: &Limits) -> Result<(ModelSpec, TimeSpec), Vec<FieldError>> {
    let mut c = Checker { errors: Vec::new() };
    let (model, time, _) = validate_gear_fields(&mut c, root, limits);
    if c.errors.is_empty() {
        Ok((model, time))
    } else {
        Err(c.errors)
    }
}

/// `model` and `time`, and the grid's steps (checked against `max_steps`).
fn validate_gear_fields(c: &mut Checker, root: &Map<String, Value>, limits: &Limits) -> (ModelSpec, TimeSpec, u64) {
    let model = validate_model(c, root);
    let time = validate_time(c, root);
    let steps = time.mesh_periods as u64 * time.steps_per_period as u64;
    if steps > limits.max_steps {
        c.error("time", format!("{steps} steps exceed the limit of {} (max_steps)", limits.max_steps));
    }
    (model, time, steps)
}

/// The standard germ of a distribution's family (what sizes of rules and partitions depend on).
fn standard_germ(d: &DistributionSpec) -> Distribution {
    match d {
        DistributionSpec::Normal { .. } => Distribution::Normal { mean: 0.0, std: 1.0 },
        DistributionSpec::Uniform { .. } => Distribution::Uniform { low: -1.0, high: 1.0 },
        // The germ's family is what matters; the distribution itself carries it.
        other => other.distribution(),
    }
}

/// The `model`: overrides that name a parameter and keep it in its domain, and the mesh contact.
fn validate_model(c: &mut Checker, root: &Map<String, Value>) -> ModelSpec {
    let mut spec = ModelSpec::default();
    let Some(m) = root.get("model") else { return spec };
    let Some(map) = m.as_object() else {
        c.error("model", format!("must be an object, not {}", kind(m)));
        return spec;
    };
    spec.parameters = validate_parameters(c, map);
    validate_contact(c, map, &mut spec);
    spec
}

/// `model.mesh_contact` and `model.backlash`: a backlash mesh gets its default clearance; a clearance with the
/// linear mesh is refused (it would be ignored, which hides a forgotten `mesh_contact`).
fn validate_contact(c: &mut Checker, map: &Map<String, Value>, spec: &mut ModelSpec) {
    if let Some(v) = map.get("mesh_contact") {
        match v.as_str() {
            Some("linear") => spec.mesh_contact = MeshContactSpec::Linear,
            Some("backlash") => spec.mesh_contact = MeshContactSpec::Backlash,
            Some(other) => {
                c.error("model.mesh_contact", format!("unknown mesh contact {other:?}; expected linear or backlash"))
            }
            None => c.error("model.mesh_contact", format!("must be \"linear\" or \"backlash\", not {}", kind(v))),
        }
    }
    match map.get("backlash") {
        None => {}
        Some(v) => match v.as_f64() {
            Some(b) if b.is_finite() && b > 0.0 && b <= MAX_BACKLASH => spec.backlash = Some(b),
            Some(b) => {
                c.error("model.backlash", format!("must be greater than 0 and at most {MAX_BACKLASH} (m), got {b}"))
            }
            None => c.error("model.backlash", format!("must be a number (m), not {}", kind(v))),
        },
    }
    if spec.backlash.is_some() && map.get("mesh_contact").and_then(Value::as_str) != Some("backlash") {
        c.error("model.backlash", "applies only with model.mesh_contact = \"backlash\"");
    }
    if spec.mesh_contact == MeshContactSpec::Backlash && spec.backlash.is_none() {
        spec.backlash = Some(DEFAULT_BACKLASH);
    }
}

/// `pc` and `stability` analyse the linear mesh; a backlash model refuses them, at each one's `method`.
fn refuse_linear_only_solvers(c: &mut Checker, root: &Map<String, Value>) {
    let Some(items) = root.get("solvers").and_then(Value::as_array) else { return };
    for (i, item) in items.iter().enumerate() {
        let method = item.get("method").and_then(Value::as_str);
        let why = match method {
            Some("pc") => {
                "intrusive pc needs the linear mesh: the backlash mesh's force has no exact Galerkin projection"
            }
            Some("stability") => "the stability scan is a Floquet analysis of the linear mesh",
            _ => continue,
        };
        c.error(
            format!("solvers[{i}].method"),
            format!("{why}; with model.mesh_contact = \"backlash\" use mc, collocation or adaptive"),
        );
    }
}

/// The parameter overrides of `model`, each known and in its domain.
fn validate_parameters(c: &mut Checker, map: &Map<String, Value>) -> BTreeMap<String, f64> {
    let mut model = BTreeMap::new();
    for (key, v) in map {
        if key == "mesh_contact" || key == "backlash" {
            continue;
        }
        let path = format!("model.{key}");
        let Some(p) = Parameter::from_name(key) else {
            c.error(path, "unknown model parameter; see GET /v1/presets/guerine2015 for the names");
            continue;
        };
        match v.as_f64() {
            Some(x) => match p.check(x) {
                Ok(()) => {
                    model.insert(key.clone(), x);
                }
                Err(why) => c.error(path, format!("{why} ({})", p.unit())),
            },
            None => c.error(path, format!("must be a number, not {}", kind(v))),
        }
    }
    model
}

/// The time grid: the preset's, with what `time` sets.
fn validate_time(c: &mut Checker, root: &Map<String, Value>) -> TimeSpec {
    let grid = TimeGrid::GUERINE2015;
    let mut time = TimeSpec { mesh_periods: grid.mesh_periods, steps_per_period: grid.steps_per_period };
    let Some(t) = root.get("time") else { return time };
    if let Some(map) = c.object(t, "time", &["mesh_periods", "steps_per_period"]) {
        if let Some(x) = c.whole(map, "time", "mesh_periods", 1, MAX_MESH_PERIODS) {
            time.mesh_periods = x as u32;
        }
        if let Some(x) = c.whole(map, "time", "steps_per_period", MIN_STEPS_PER_PERIOD, MAX_STEPS_PER_PERIOD) {
            time.steps_per_period = x as u32;
        }
    }
    time
}

/// The outputs to report, in the order of [`OUTPUTS`] (the eight coordinates when `outputs` is absent).
fn validate_outputs(c: &mut Checker, root: &Map<String, Value>) -> Vec<String> {
    let all: Vec<String> = OUTPUTS[..8].iter().map(|s| s.to_string()).collect();
    let Some(v) = root.get("outputs") else { return all };
    let Some(items) = v.as_array() else {
        c.error("outputs", format!("must be an array of output names, not {}", kind(v)));
        return all;
    };
    if items.is_empty() {
        c.error("outputs", "must name at least one output");
    }
    let mut out = Vec::new();
    for (i, item) in items.iter().enumerate() {
        match item.as_str() {
            Some(name) if OUTPUTS.contains(&name) => {
                if out.iter().any(|o| o == name) {
                    c.error(format!("outputs[{i}]"), format!("{name} is listed twice"));
                } else {
                    out.push(name.to_string());
                }
            }
            Some(name) => c.error(
                format!("outputs[{i}]"),
                format!("unknown output {name:?}; expected one of {}", OUTPUTS.join(", ")),
            ),
            None => c.error(format!("outputs[{i}]"), format!("must be a string, not {}", kind(item))),
        }
    }
    // Report in the order of Q, then dte and mesh_force, whatever order they were asked in.
    out.sort_by_key(|o| OUTPUTS.iter().position(|c| c == o));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::spec::{SolverSpec, StabilityScheme};
    use serde_json::json;

    fn errors(v: Value) -> Vec<FieldError> {
        validate_value(&v, &Limits::default()).unwrap_err()
    }

    #[test]
    fn every_example_is_accepted() {
        // Every spec in examples/, read from the directory so that a new one cannot be left out.
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples");
        let mut names: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        names.sort();
        assert!(names.len() >= 12, "examples/ holds {} specs", names.len());
        for path in names {
            let body = std::fs::read(&path).unwrap();
            let spec = parse_spec(&body, &Limits::default()).unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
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
            SolverSpec::Adaptive {
                tolerance: 1e-3,
                max_runs: 20_000,
                label: "adaptive-1e-3".into(),
                draws: None,
                seed: None
            }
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
    fn quantities_get_defaults_and_their_problems_are_listed_with_paths() {
        let spec = validate_value(&json!({
            "uncertain": [{ "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } }],
            "solvers": [{ "method": "pc", "order": 2 }],
            "outputs": ["mesh_force", "dte", "x1"],
            "quantities": [{ "output": "dte", "statistic": "rms" },
                           { "output": "dynamic_factor", "window": { "from_period": 50, "to_period": 100 }, "thresholds": [1.5], "label": "DF" }]
        }), &Limits::default()).unwrap();
        assert_eq!(spec.outputs, ["x1", "dte", "mesh_force"]);
        assert_eq!(spec.quantities[0].label, "rms(dte)");
        assert_eq!(spec.quantities[0].window, crate::jobs::WindowSpec { from_period: 80, to_period: 100 });
        assert_eq!(spec.quantities[1].label, "DF");
        assert_eq!(spec.probabilities.as_deref(), Some(&crate::uq::qoi::DEFAULT_PROBABILITIES[..]));
        assert_eq!(spec.draws, Some(20_000));
        let e = errors(json!({
            "uncertain": [{ "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } }],
            "solvers": [{ "method": "pc", "order": 2 }],
            "outputs": ["dtee"],
            "quantities": [{ "output": "dte", "statistic": "mean" }, { "output": "contact_loss", "statistic": "max" },
                           { "output": "x1" }, { "output": "speed", "statistic": "rms" },
                           { "output": "dte", "statistic": "rms", "window": { "from_period": 10, "to_period": 101 } },
                           { "output": "dte", "statistic": "rms", "window": { "from_period": 60, "to_period": 60 }, "label": "e" },
                           { "output": "dte", "statistic": "rms", "thresholds": ["x"], "label": "t" },
                           { "output": "x1", "statistic": "max", "label": "same" }, { "output": "x2", "statistic": "max", "label": "same" }],
            "probabilities": [0, 0.5, 1],
            "draws": 3
        }));
        let paths: Vec<&str> = e.iter().map(|f| f.path.as_str()).collect();
        for expected in [
            "outputs[0]",
            "quantities[0].statistic",
            "quantities[1].statistic",
            "quantities[2].statistic",
            "quantities[3].output",
            "quantities[4].window.to_period",
            "quantities[5].window",
            "quantities[6].thresholds[0]",
            "quantities[8].label",
            "probabilities[0]",
            "probabilities[2]",
            "draws",
        ] {
            assert!(paths.contains(&expected), "{expected} missing from {paths:?}");
        }
    }

    #[test]
    fn the_backlash_mesh_gets_its_default_and_bad_contact_fields_are_refused_with_their_paths() {
        let one =
            json!([{ "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } }]);
        let spec = validate_value(
            &json!({ "model": { "mesh_contact": "backlash" }, "uncertain": one, "solvers": [{ "method": "mc", "samples": 10 }] }),
            &Limits::default(),
        )
        .unwrap();
        assert_eq!(spec.model.mesh_contact, MeshContactSpec::Backlash);
        assert_eq!(spec.model.backlash, Some(DEFAULT_BACKLASH));
        assert_eq!(spec.model.contact(), crate::model::MeshContact::Backlash(1e-4));
        // The normalised spec round-trips, and a linear one leaves the contact out (as before it existed).
        let text = serde_json::to_value(&spec).unwrap();
        assert_eq!(text["model"], json!({ "mesh_contact": "backlash", "backlash": 1e-4 }));
        assert_eq!(serde_json::from_value::<JobSpec>(text).unwrap(), spec);
        let linear = validate_value(
            &json!({ "model": { "density": 7800 }, "uncertain": one, "solvers": [{ "method": "pc", "order": 2 }] }),
            &Limits::default(),
        )
        .unwrap();
        assert_eq!(serde_json::to_value(&linear).unwrap()["model"], json!({ "density": 7800.0 }));
        let cases = [
            (json!({ "mesh_contact": "backlash", "backlash": -1e-4 }), "model.backlash"),
            (json!({ "mesh_contact": "backlash", "backlash": 0 }), "model.backlash"),
            (json!({ "mesh_contact": "backlash", "backlash": "wide" }), "model.backlash"),
            (json!({ "backlash": 1e-4 }), "model.backlash"),
            (json!({ "mesh_contact": "linear", "backlash": 1e-4 }), "model.backlash"),
            (json!({ "mesh_contact": "hertz" }), "model.mesh_contact"),
            (json!({ "mesh_contact": 1 }), "model.mesh_contact"),
        ];
        for (model, path) in cases {
            let e = errors(json!({ "model": model, "uncertain": one, "solvers": [{ "method": "mc", "samples": 10 }] }));
            assert_eq!(e.len(), 1, "{model}: {e:?}");
            assert_eq!(e[0].path, path, "{model}: {e:?}");
        }
        let e = errors(json!({
            "model": { "mesh_contact": "backlash" }, "uncertain": one,
            "solvers": [{ "method": "mc", "samples": 10 }, { "method": "pc", "order": 2 }, { "method": "stability" },
                        { "method": "collocation", "nodes": 3 }, { "method": "adaptive" }]
        }));
        let paths: Vec<&str> = e.iter().map(|f| f.path.as_str()).collect();
        assert_eq!(paths, ["solvers[1].method", "solvers[2].method"], "{e:?}");
        for f in &e {
            assert!(f.message.contains("mc, collocation or adaptive"), "{}", f.message);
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
