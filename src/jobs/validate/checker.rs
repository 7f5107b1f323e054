//! The problem collector and its typed field readers: each reader records what is wrong with a field (with
//! its path) and returns the value only when it is right, so validation goes on past the first problem.

use serde_json::{Map, Value};

use super::FieldError;

/// Floats at or past this do not fit a `u64` (whose largest value is about 1.845e19), so a whole number
/// written as a float must stay below it.
const U64_FLOAT_BOUND: f64 = 1.8e19;

/// The problems found so far, in the order they were found.
pub(super) struct Checker {
    pub(super) errors: Vec<FieldError>,
}

impl Checker {
    /// Records a problem at `path`.
    pub(super) fn error(&mut self, path: impl Into<String>, message: impl Into<String>) {
        self.errors.push(FieldError { path: path.into(), message: message.into() });
    }

    /// The object at `path`, with a problem for each key not in `known`.
    pub(super) fn object<'v>(
        &mut self,
        value: &'v Value,
        path: &str,
        known: &[&str],
    ) -> Option<&'v Map<String, Value>> {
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

    /// The required finite number `key`.
    pub(super) fn number(&mut self, map: &Map<String, Value>, path: &str, key: &str) -> Option<f64> {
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

    /// The whole number `key` in `min..=max`, when present (a float with no fraction counts).
    pub(super) fn whole(&mut self, map: &Map<String, Value>, path: &str, key: &str, min: u64, max: u64) -> Option<u64> {
        let v = map.get(key)?;
        let p = join(path, key);
        let Some(x) = v
            .as_u64()
            .or_else(|| v.as_f64().filter(|f| f.fract() == 0.0 && *f >= 0.0 && *f < U64_FLOAT_BOUND).map(|f| f as u64))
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

    /// The string `key`, when present.
    pub(super) fn string<'v>(&mut self, map: &'v Map<String, Value>, path: &str, key: &str) -> Option<&'v str> {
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

/// The path of `key` inside `path`.
pub(super) fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// What a JSON value is, for messages.
pub(crate) fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}
