//! The `uncertain` list: which parameters are uncertain and how each is distributed.

use std::collections::HashSet;

use serde_json::{Map, Value};

use super::checker::{join, kind, Checker};
use crate::jobs::spec::{DistributionSpec, Limits, UncertainSpec};
use crate::model::{Parameter, Variability};

/// How far (in standard deviations) a normal distribution must stay inside its parameter's domain.
const NORMAL_DOMAIN_SIGMAS: f64 = 5.0;

/// The valid entries of `uncertain`, with a problem for each invalid one.
pub(super) fn validate_uncertain(c: &mut Checker, root: &Map<String, Value>, limits: &Limits) -> Vec<UncertainSpec> {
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
        let param = parameter(c, map, &path, &mut seen);
        let dpath = join(&path, "distribution");
        let Some(dv) = map.get("distribution") else {
            c.error(dpath, "is required");
            continue;
        };
        if let (Some(p), Some(d)) = (param, distribution(c, dv, &dpath)) {
            check_domain(c, p, d, &dpath);
            out.push(UncertainSpec { parameter: p.name().to_string(), distribution: d });
        }
    }
    out
}

/// The entry's `parameter`: a known one that may be uncertain and is not listed twice (`seen`).
fn parameter(
    c: &mut Checker,
    map: &Map<String, Value>,
    path: &str,
    seen: &mut HashSet<Parameter>,
) -> Option<Parameter> {
    let ppath = join(path, "parameter");
    match map.get("parameter").map(|v| v.as_str()) {
        None => {
            c.error(ppath, "is required");
            None
        }
        Some(None) => {
            c.error(ppath, "must be a string");
            None
        }
        Some(Some(name)) => match Parameter::from_name(name) {
            None => {
                c.error(ppath, format!("unknown parameter {name:?}"));
                None
            }
            Some(p) => match p.variability() {
                Variability::Fixed(why) => {
                    c.error(ppath, format!("{name} cannot be uncertain: {why}"));
                    None
                }
                Variability::Uncertain { .. } => {
                    if !seen.insert(p) {
                        c.error(ppath, format!("{name} is listed twice"));
                    }
                    Some(p)
                }
            },
        },
    }
}

/// The entry's `distribution` at `dpath`, when it is a valid one.
fn distribution(c: &mut Checker, dv: &Value, dpath: &str) -> Option<DistributionSpec> {
    let Some(dmap) = dv.as_object() else {
        c.error(dpath, format!("must be an object, not {}", kind(dv)));
        return None;
    };
    match dmap.get("kind").and_then(Value::as_str) {
        Some("normal") => {
            c.object(dv, dpath, &["kind", "mean", "std"]);
            let (mean, std) = (c.number(dmap, dpath, "mean"), c.number(dmap, dpath, "std"));
            match (mean, std) {
                (Some(_), Some(s)) if s <= 0.0 => {
                    c.error(join(dpath, "std"), "must be greater than 0");
                    None
                }
                (Some(m), Some(s)) => Some(DistributionSpec::Normal { mean: m, std: s }),
                _ => None,
            }
        }
        Some("uniform") => {
            c.object(dv, dpath, &["kind", "low", "high"]);
            let (low, high) = (c.number(dmap, dpath, "low"), c.number(dmap, dpath, "high"));
            match (low, high) {
                (Some(l), Some(h)) if l >= h => {
                    c.error(join(dpath, "high"), format!("must be greater than low ({l})"));
                    None
                }
                (Some(l), Some(h)) => Some(DistributionSpec::Uniform { low: l, high: h }),
                _ => None,
            }
        }
        Some(other) => {
            c.error(join(dpath, "kind"), format!("unknown distribution {other:?}; expected normal or uniform"));
            None
        }
        None => {
            c.error(join(dpath, "kind"), "is required: normal or uniform");
            None
        }
    }
}

/// The distribution's range (a normal's mean +/- [`NORMAL_DOMAIN_SIGMAS`] std) must stay in the parameter's
/// domain; one problem names the first end outside it.
fn check_domain(c: &mut Checker, p: Parameter, d: DistributionSpec, dpath: &str) {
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
            c.error(dpath, format!("{what} must stay in {}'s domain, but {x} {why}", p.name()));
            break;
        }
    }
}
