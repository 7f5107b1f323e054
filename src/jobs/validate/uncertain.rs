//! The `uncertain` list: which parameters are uncertain and how each is distributed.

use std::collections::HashSet;

use serde_json::{Map, Value};

use super::checker::{join, kind, Checker};
use super::distributions::{check_domain, distribution};
use crate::jobs::spec::{Limits, UncertainSpec};
use crate::model::{Parameter, Variability};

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
