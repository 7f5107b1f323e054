//! The `quantities`, `probabilities` and `draws` of a spec: every problem named with its path.

use serde_json::{Map, Value};

use super::checker::{kind, Checker};
use crate::jobs::schema::{quantity_outputs, NOT_QUANTITIES, QUANTITY_ONLY, STATISTICS};
use crate::jobs::spec::{QuantitySpec, WindowSpec};
use crate::uq::qoi::{Window, DEFAULT_DRAWS, DEFAULT_PROBABILITIES};

/// The fields of one quantity.
const QUANTITY_FIELDS: &[&str] = &["output", "statistic", "window", "thresholds", "label"];
/// Most quantities in a job, thresholds in a quantity, and probabilities.
const MAX_QUANTITIES: usize = 64;
const MAX_THRESHOLDS: usize = 64;
const MAX_PROBABILITIES: usize = 99;
/// Fewest and most surrogate draws, of the job and of a solver.
pub(super) const MIN_DRAWS: u64 = 100;
pub(super) const MAX_DRAWS: u64 = 1_000_000;
/// Longest quantity label, in characters.
const MAX_LABEL_CHARS: usize = 64;

/// What the three fields come to, normalised.
pub(super) struct Quantities {
    pub(super) quantities: Vec<QuantitySpec>,
    pub(super) probabilities: Option<Vec<f64>>,
    pub(super) draws: Option<u64>,
}

/// Validates `quantities`, `probabilities` and `draws` for a run of `mesh_periods`.
pub(super) fn validate_quantities(c: &mut Checker, root: &Map<String, Value>, mesh_periods: u32) -> Quantities {
    let mut quantities: Vec<QuantitySpec> = Vec::new();
    if let Some(v) = root.get("quantities") {
        match v.as_array() {
            None => c.error("quantities", format!("must be an array of quantities, not {}", kind(v))),
            Some(items) => {
                if items.len() > MAX_QUANTITIES {
                    c.error("quantities", format!("at most {MAX_QUANTITIES} quantities; got {}", items.len()));
                }
                for (i, item) in items.iter().enumerate() {
                    let path = format!("quantities[{i}]");
                    if let Some(q) = quantity(c, item, &path, mesh_periods) {
                        if quantities.iter().any(|o| o.label == q.label) {
                            c.error(format!("{path}.label"), format!("{:?} is the label of another quantity", q.label));
                        }
                        quantities.push(q);
                    }
                }
            }
        }
    }
    let probabilities = root.get("probabilities").map(|v| probabilities(c, v));
    let draws = if root.contains_key("draws") { c.whole(root, "", "draws", MIN_DRAWS, MAX_DRAWS) } else { None };
    if quantities.is_empty() {
        return Quantities { quantities, probabilities, draws };
    }
    Quantities {
        quantities,
        probabilities: Some(probabilities.unwrap_or_else(|| DEFAULT_PROBABILITIES.to_vec())),
        draws: Some(draws.unwrap_or(DEFAULT_DRAWS)),
    }
}

/// One quantity, normalised, or None if it has a problem (listed in `c`).
fn quantity(c: &mut Checker, item: &Value, path: &str, mesh_periods: u32) -> Option<QuantitySpec> {
    let errors = c.errors.len();
    let map = c.object(item, path, QUANTITY_FIELDS)?;
    let output = match map.get("output") {
        None => {
            c.error(format!("{path}.output"), "is required");
            None
        }
        Some(v) => match v.as_str() {
            Some(name) if NOT_QUANTITIES.contains(&name) => {
                c.error(
                    format!("{path}.output"),
                    format!(
                        "{name} is an indicator series, of which no quantity takes a statistic: the share of the \
                         window's steps with the teeth apart is the quantity contact_loss"
                    ),
                );
                None
            }
            Some(name) if quantity_outputs().any(|o| o == name) => Some(name.to_string()),
            _ => {
                let known: Vec<&str> = quantity_outputs().collect();
                c.error(format!("{path}.output"), format!("unknown output {v}; expected one of {}", known.join(", ")));
                None
            }
        },
    };
    let statistic = c.string(map, path, "statistic").map(str::to_string);
    let series = output.as_deref().map(|o| !QUANTITY_ONLY.contains(&o));
    match (&statistic, series) {
        (Some(s), Some(true)) if !STATISTICS.iter().any(|k| k.name() == s) => {
            let names: Vec<&str> = STATISTICS.iter().map(|k| k.name()).collect();
            c.error(
                format!("{path}.statistic"),
                format!("unknown statistic {s:?}; expected one of {}", names.join(", ")),
            )
        }
        (None, Some(true)) => c.error(format!("{path}.statistic"), "is required for a series output"),
        (Some(_), Some(false)) => {
            c.error(format!("{path}.statistic"), format!("{} takes no statistic", output.as_deref().unwrap_or("")))
        }
        _ => {}
    }
    let window = window(c, map, path, mesh_periods);
    let mut thresholds = Vec::new();
    if let Some(v) = map.get("thresholds") {
        match v.as_array() {
            None => c.error(format!("{path}.thresholds"), format!("must be an array of numbers, not {}", kind(v))),
            Some(items) => {
                if items.len() > MAX_THRESHOLDS {
                    c.error(format!("{path}.thresholds"), format!("at most {MAX_THRESHOLDS} thresholds"));
                }
                for (k, t) in items.iter().enumerate() {
                    match t.as_f64() {
                        Some(x) if x.is_finite() => thresholds.push(x),
                        _ => c.error(
                            format!("{path}.thresholds[{k}]"),
                            format!("must be a finite number, not {}", kind(t)),
                        ),
                    }
                }
            }
        }
    }
    let label = match c.string(map, path, "label") {
        Some(l) if l.is_empty() || l.chars().count() > MAX_LABEL_CHARS => {
            c.error(format!("{path}.label"), format!("must be 1 to {MAX_LABEL_CHARS} characters"));
            None
        }
        Some(l) => Some(l.to_string()),
        None => None,
    };
    if c.errors.len() > errors {
        return None;
    }
    let output = output?;
    let label = label.unwrap_or_else(|| match &statistic {
        Some(s) => format!("{s}({output})"),
        None => output.clone(),
    });
    Some(QuantitySpec { output, statistic, window: window?, thresholds, label })
}

/// A quantity's window: `0 <= from_period < to_period <= mesh_periods` (the default when left out).
fn window(c: &mut Checker, map: &Map<String, Value>, path: &str, mesh_periods: u32) -> Option<WindowSpec> {
    let (from, to) = Window::default_periods(mesh_periods);
    let Some(v) = map.get("window") else { return Some(WindowSpec { from_period: from, to_period: to }) };
    let path = format!("{path}.window");
    let w = c.object(v, &path, &["from_period", "to_period"])?;
    for key in ["from_period", "to_period"] {
        if !w.contains_key(key) {
            c.error(format!("{path}.{key}"), "is required");
        }
    }
    let from = c.whole(w, &path, "from_period", 0, u32::MAX as u64);
    let to = c.whole(w, &path, "to_period", 0, u32::MAX as u64);
    let (from, to) = (from? as u32, to? as u32);
    if to > mesh_periods {
        c.error(
            format!("{path}.to_period"),
            format!("must be at most the run's {mesh_periods} mesh periods; got {to}"),
        );
        return None;
    }
    if from >= to {
        c.error(path, format!("is empty: from_period {from} must be below to_period {to}"));
        return None;
    }
    Some(WindowSpec { from_period: from, to_period: to })
}

/// The quantile probabilities, each in (0, 1).
fn probabilities(c: &mut Checker, v: &Value) -> Vec<f64> {
    let Some(items) = v.as_array() else {
        c.error("probabilities", format!("must be an array of numbers in (0, 1), not {}", kind(v)));
        return Vec::new();
    };
    if items.is_empty() || items.len() > MAX_PROBABILITIES {
        c.error("probabilities", format!("must hold 1 to {MAX_PROBABILITIES} probabilities"));
    }
    let mut out = Vec::new();
    for (k, p) in items.iter().enumerate() {
        match p.as_f64() {
            Some(x) if x > 0.0 && x < 1.0 => out.push(x),
            _ => c.error(format!("probabilities[{k}]"), format!("must be a number in (0, 1), not {p}")),
        }
    }
    out
}
