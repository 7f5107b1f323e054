//! The `sweep` of a spec: one deterministic model parameter and its values, every problem with its path.

use serde_json::{Map, Value};

use super::checker::{kind, Checker};
use crate::jobs::spec::{SolverSpec, SweepSpacing, SweepSpec, UncertainSpec};
use crate::model::Parameter;

/// The fields of `sweep`.
const FIELDS: &[&str] = &["parameter", "values", "from", "to", "points", "spacing"];
/// Fewest and most points of a sweep (each point is a whole study; the sample-step budget counts them all).
pub(crate) const MIN_POINTS: u64 = 2;
pub(crate) const MAX_POINTS: u64 = 1000;

/// Validates `sweep` against the job's uncertain parameters; None when absent (or null, as the OpenAPI
/// document allows) or wrong.
pub(super) fn validate_sweep(
    c: &mut Checker,
    root: &Map<String, Value>,
    uncertain: &[UncertainSpec],
) -> Option<SweepSpec> {
    let v = root.get("sweep").filter(|v| !v.is_null())?;
    let map = c.object(v, "sweep", FIELDS)?;
    // A null field is an absent one, as the OpenAPI document's nullable fields say.
    let map: Map<String, Value> =
        map.iter().filter(|(_, v)| !v.is_null()).map(|(k, v)| (k.clone(), v.clone())).collect();
    let map = &map;
    let errors = c.errors.len();
    let parameter = match map.get("parameter") {
        None => {
            c.error("sweep.parameter", "is required");
            None
        }
        Some(Value::String(name)) => match Parameter::from_name(name) {
            None => {
                c.error(
                    "sweep.parameter",
                    format!("unknown model parameter {name:?}; see GET /v1/presets/guerine2015"),
                );
                None
            }
            Some(_) if uncertain.iter().any(|u| &u.parameter == name) => {
                c.error("sweep.parameter", format!("{name} is uncertain; a sweep's parameter must be deterministic"));
                None
            }
            Some(p) => Some(p),
        },
        Some(other) => {
            c.error("sweep.parameter", format!("must be a string, not {}", kind(other)));
            None
        }
    };
    let spacing = match map.get("spacing") {
        None => None,
        Some(Value::String(s)) if s == "linear" => Some(SweepSpacing::Linear),
        Some(Value::String(s)) if s == "log" => Some(SweepSpacing::Log),
        Some(other) => {
            c.error("sweep.spacing", format!("must be \"linear\" or \"log\", not {other}"));
            None
        }
    };
    let range = ["from", "to", "points", "spacing"].iter().any(|k| map.contains_key(*k));
    let mut spec =
        SweepSpec { parameter: String::new(), values: None, from: None, to: None, points: None, spacing: None };
    match (map.get("values"), range) {
        (Some(_), true) => c.error("sweep", "give either values or from, to and points, not both"),
        (None, false) => c.error("sweep", "give values, or from, to and points"),
        (Some(v), false) => spec.values = listed(c, v, parameter),
        (None, true) => {
            let from = c.number(map, "sweep", "from");
            let to = c.number(map, "sweep", "to");
            let points = if map.contains_key("points") {
                c.whole(map, "sweep", "points", MIN_POINTS, MAX_POINTS)
            } else {
                c.error("sweep.points", "is required");
                None
            };
            let spacing = spacing.unwrap_or(SweepSpacing::Linear);
            if let (Some(from), Some(to)) = (from, to) {
                if from == to {
                    c.error("sweep.to", "must differ from from");
                }
                if spacing == SweepSpacing::Log {
                    for (key, x) in [("from", from), ("to", to)] {
                        if x <= 0.0 {
                            c.error(
                                format!("sweep.{key}"),
                                format!("must be greater than 0 with log spacing; got {x}"),
                            );
                        }
                    }
                }
            }
            (spec.from, spec.to, spec.points, spec.spacing) = (from, to, points.map(|p| p as u32), Some(spacing));
        }
    }
    let parameter = parameter?;
    spec.parameter = parameter.name().to_string();
    if c.errors.len() > errors {
        return None;
    }
    // Every generated value must be one the parameter may take (a tooth count must stay whole).
    if spec.values.is_none() {
        if let Some(bad) = spec.swept_values().into_iter().find(|&x| parameter.check(x).is_err()) {
            let why = parameter.check(bad).unwrap_err();
            c.error(
                "sweep",
                format!("the sweep reaches {} = {bad}, which {why} ({})", parameter.name(), parameter.unit()),
            );
            return None;
        }
    }
    Some(spec)
}

/// The listed `values`: 2 to [`MAX_POINTS`] finite numbers in the parameter's domain.
fn listed(c: &mut Checker, v: &Value, parameter: Option<Parameter>) -> Option<Vec<f64>> {
    let Some(items) = v.as_array() else {
        c.error("sweep.values", format!("must be an array of numbers, not {}", kind(v)));
        return None;
    };
    if (items.len() as u64) < MIN_POINTS || items.len() as u64 > MAX_POINTS {
        c.error("sweep.values", format!("must hold {MIN_POINTS} to {MAX_POINTS} values; got {}", items.len()));
        return None;
    }
    let mut values = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let path = format!("sweep.values[{i}]");
        match item.as_f64().filter(|x| x.is_finite()) {
            None => c.error(path, format!("must be a finite number, not {}", kind(item))),
            Some(x) => match parameter.map(|p| (p, p.check(x))) {
                Some((p, Err(why))) => c.error(path, format!("{why} ({})", p.unit())),
                _ => values.push(x),
            },
        }
    }
    (values.len() == items.len()).then_some(values)
}

/// What a sweep refuses of the rest of the spec: a stability scan (it has no QoIs), `sensitivity`, and
/// `outputs` (a sweep keeps QoIs, never series).
pub(super) fn check_compatible(c: &mut Checker, root: &Map<String, Value>, solvers: &[SolverSpec]) {
    for (i, s) in solvers.iter().enumerate() {
        if matches!(s, SolverSpec::Stability { .. }) {
            c.error(format!("solvers[{i}].method"), "a sweep keeps QoI statistics, which a stability scan has none of");
        }
    }
    if root.get("sensitivity").is_some_and(|v| v.as_bool() == Some(true)) {
        c.error("sensitivity", "is not available in a sweep");
    }
    if root.contains_key("outputs") {
        c.error("outputs", "a sweep reports quantities, not series: name them in quantities instead");
    }
}
