//! The `gear` model's `config` and `input`, read from UM-Bridge requests, and the job spec of one evaluation.
//!
//! An evaluation is the deterministic case of a job: each of the config's parameters is "uncertain" with a
//! point mass at its input value, and the one solver is collocation with one node, whose Gauss node is the
//! distribution's mean whatever its width. So the series it gives are exactly those `gearuq run` reports as
//! the mean of a `collocation` solver with `nodes: 1` when each parameter is normal about the same value.

use std::collections::BTreeMap;

use serde_json::{Map, Value};

use super::UmbridgeError;
use crate::jobs::{self, json_kind as kind, DistributionSpec, JobSpec, Limits, SolverSpec, TimeSpec, UncertainSpec};
use crate::model::{Parameter, Variability, COORDINATES};
use crate::uq::qoi;

/// The keys a `config` may have.
const CONFIG_KEYS: &[&str] = &["parameters", "outputs", "model", "time"];
/// The parameters when `config.parameters` is left out.
const DEFAULT_PARAMETERS: &[&str] = &["wheel_radius"];
/// The outputs when `config.outputs` is left out.
const DEFAULT_OUTPUTS: &[&str] = &["rms(dte)"];
/// The label of the one solver of an evaluation's job.
const SOLVER_LABEL: &str = "umbridge";
/// The gear quantities that are series, by name.
const GEAR_SERIES: &[(&str, qoi::Output)] =
    &[("dte", qoi::Output::Dte), ("mesh_force", qoi::Output::MeshForce), ("separated", qoi::Output::Separated)];

/// One requested output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// A coordinate of Q, by its index: a series over the whole grid, from the job's run.
    Coordinate(usize),
    /// A gear quantity (`dte`, `mesh_force`, `separated`): a series over the whole grid, along the run's
    /// trajectory.
    GearSeries(qoi::Output),
    /// A quantity of interest over the default window (the last 20 % of the mesh periods): one number.
    Qoi(qoi::Quantity),
}

impl Output {
    /// The output of an API name: a coordinate, `dte`, `mesh_force`, `dynamic_factor`, `contact_loss`, or
    /// `STATISTIC(SERIES)` such as `rms(dte)` or `max_abs(x1)`.
    fn from_name(name: &str) -> Option<Output> {
        let series = |n: &str| -> Option<qoi::Output> {
            match COORDINATES.iter().position(|c| *c == n) {
                Some(i) => Some(qoi::Output::Coordinate(i)),
                None => GEAR_SERIES.iter().find(|(s, _)| *s == n).map(|&(_, o)| o),
            }
        };
        match name {
            "dynamic_factor" => return Some(Output::Qoi(qoi::Quantity::DynamicFactor)),
            "contact_loss" => return Some(Output::Qoi(qoi::Quantity::ContactLoss)),
            _ => {}
        }
        if let Some((statistic, rest)) = name.split_once('(') {
            let statistic = qoi::Statistic::from_name(statistic)?;
            let output = series(rest.strip_suffix(')')?)?;
            // As in a job's quantities: an indicator's share of the window is contact_loss, not a statistic.
            if output.is_indicator() {
                return None;
            }
            return Some(Output::Qoi(qoi::Quantity::Statistic { output, statistic }));
        }
        match series(name)? {
            qoi::Output::Coordinate(i) => Some(Output::Coordinate(i)),
            gear => Some(Output::GearSeries(gear)),
        }
    }
}

/// A validated `config`: what the model's sizes and evaluations depend on.
#[derive(Debug, Clone, PartialEq)]
pub struct GearConfig {
    /// The parameters the input vector holds, in its order.
    pub parameters: Vec<Parameter>,
    /// The outputs, in the order asked for.
    pub outputs: Vec<Output>,
    /// Overrides of preset values (never one of `parameters`), and the mesh contact.
    pub model: crate::jobs::ModelSpec,
    /// The time grid.
    pub time: TimeSpec,
}

impl GearConfig {
    /// Reads a request's `config` (absent or `null` is `{}`), under the job limits.
    pub fn parse(config: Option<&Value>, limits: &Limits) -> Result<GearConfig, UmbridgeError> {
        let empty = Map::new();
        let root = match config {
            None | Some(Value::Null) => &empty,
            Some(Value::Object(map)) => map,
            Some(other) => return Err(invalid(format!("config must be an object, not {}", kind(other)))),
        };
        if let Some(key) = root.keys().find(|k| !CONFIG_KEYS.contains(&k.as_str())) {
            return Err(invalid(format!(
                "config.{key} is not a field of the gear model's config; expected {}",
                CONFIG_KEYS.join(", ")
            )));
        }
        // `model` and `time` mean what they mean in a job spec: the job validator reads them.
        let (model, time) = jobs::validate_gear(root, limits).map_err(|errors| {
            let problems: Vec<String> = errors.iter().map(|e| format!("config.{}: {}", e.path, e.message)).collect();
            invalid(problems.join("; "))
        })?;
        let parameters = parameters(root.get("parameters"), &model.parameters, limits)?;
        let outputs = outputs(root.get("outputs"))?;
        Ok(GearConfig { parameters, outputs, model, time })
    }

    /// The grid's number of points (time 0 included): the length of a series output.
    pub fn points(&self) -> usize {
        self.time.mesh_periods as usize * self.time.steps_per_period as usize + 1
    }

    /// The length of each output vector.
    pub fn output_sizes(&self) -> Vec<usize> {
        self.outputs
            .iter()
            .map(|o| match o {
                Output::Coordinate(_) | Output::GearSeries(_) => self.points(),
                Output::Qoi(_) => 1,
            })
            .collect()
    }

    /// The QoI of an [`Output::Qoi`] quantity: over the default window of the config's grid.
    pub fn qoi(&self, quantity: qoi::Quantity) -> qoi::Qoi {
        qoi::Qoi { quantity, window: qoi::Window::default_for(self.time.mesh_periods, self.time.steps_per_period) }
    }

    /// Whether any output is taken along the run's trajectory (a gear series or a QoI).
    pub fn needs_trajectory(&self) -> bool {
        self.outputs.iter().any(|o| !matches!(o, Output::Coordinate(_)))
    }

    /// The job spec of the evaluation at `values` (one per parameter, already checked by [`check_input`]).
    pub fn job_spec(&self, values: &[f64]) -> JobSpec {
        let uncertain = self
            .parameters
            .iter()
            .zip(values)
            .map(|(p, &mean)| UncertainSpec {
                parameter: p.name().to_string(),
                // A point mass: the one-node rule evaluates the mean only, so the width never enters.
                distribution: DistributionSpec::Normal { mean, std: 0.0 },
            })
            .collect();
        let mut coordinates: Vec<String> = Vec::new();
        for o in &self.outputs {
            if let Output::Coordinate(i) = *o {
                coordinates.push(COORDINATES[i].to_string());
            }
        }
        JobSpec {
            name: None,
            preset: jobs::PRESETS[0].to_string(),
            model: self.model.clone(),
            time: self.time,
            uncertain,
            solvers: vec![SolverSpec::Collocation {
                nodes: 1,
                label: SOLVER_LABEL.to_string(),
                draws: None,
                seed: None,
            }],
            outputs: coordinates,
            quantities: Vec::new(),
            probabilities: None,
            draws: None,
            correlation: None,
            sensitivity: false,
            sweep: None,
        }
    }
}

/// The values of the one input vector of `Evaluate`: exactly one vector with a value in each parameter's domain.
pub fn check_input(input: Option<&Value>, config: &GearConfig) -> Result<Vec<f64>, UmbridgeError> {
    let d = config.parameters.len();
    let Some(input) = input else {
        return Err(invalid(format!("input is required: [[...]], one vector of {d} values")));
    };
    let Some(vectors) = input.as_array() else {
        return Err(invalid(format!("input must be an array of vectors, not {}", kind(input))));
    };
    if vectors.len() != 1 {
        return Err(invalid(format!(
            "input must hold exactly 1 vector (the parameters' values), not {}",
            vectors.len()
        )));
    }
    let Some(items) = vectors[0].as_array() else {
        return Err(invalid(format!("input[0] must be an array of numbers, not {}", kind(&vectors[0]))));
    };
    if items.len() != d {
        return Err(invalid(format!(
            "input[0] has {} values; the config's parameters ({}) need {d}",
            items.len(),
            names(&config.parameters)
        )));
    }
    let mut values = Vec::with_capacity(d);
    for (i, (item, p)) in items.iter().zip(&config.parameters).enumerate() {
        let Some(x) = item.as_f64() else {
            return Err(invalid(format!("input[0][{i}] ({p}) must be a number, not {}", kind(item))));
        };
        p.check(x).map_err(|why| invalid(format!("input[0][{i}] ({p}) = {x}: {why}{}", unit(*p))))?;
        values.push(x);
    }
    Ok(values)
}

/// `config.parameters`: known parameters that may vary, each once, none also set in `config.model`.
fn parameters(
    v: Option<&Value>,
    model: &BTreeMap<String, f64>,
    limits: &Limits,
) -> Result<Vec<Parameter>, UmbridgeError> {
    let Some(v) = v else {
        return Ok(DEFAULT_PARAMETERS.iter().map(|n| Parameter::from_name(n).expect("a known parameter")).collect());
    };
    let items = v
        .as_array()
        .ok_or_else(|| invalid(format!("config.parameters must be an array of parameter names, not {}", kind(v))))?;
    if items.is_empty() {
        return Err(invalid("config.parameters must name at least one parameter"));
    }
    if items.len() > limits.max_uncertain {
        return Err(invalid(format!(
            "config.parameters: {} parameters exceed the limit of {} (max_uncertain)",
            items.len(),
            limits.max_uncertain
        )));
    }
    let mut out: Vec<Parameter> = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let path = format!("config.parameters[{i}]");
        let name = item.as_str().ok_or_else(|| invalid(format!("{path} must be a string, not {}", kind(item))))?;
        let p = Parameter::from_name(name).ok_or_else(|| invalid(format!("{path}: unknown parameter {name:?}")))?;
        if let Variability::Fixed(why) = p.variability() {
            return Err(invalid(format!("{path}: {name} cannot be an input: {why}")));
        }
        if out.contains(&p) {
            return Err(invalid(format!("{path}: {name} is listed twice")));
        }
        if model.contains_key(name) {
            return Err(invalid(format!("{path}: {name} is also set in config.model; an input cannot be both")));
        }
        out.push(p);
    }
    Ok(out)
}

/// `config.outputs`: series and QoIs, each once, in the order asked.
fn outputs(v: Option<&Value>) -> Result<Vec<Output>, UmbridgeError> {
    let default: Vec<Value> = DEFAULT_OUTPUTS.iter().map(|&s| Value::from(s)).collect();
    let (items, prefix) = match v {
        None => (default.as_slice(), "the default output"),
        Some(Value::Array(items)) => (items.as_slice(), "config.outputs"),
        Some(other) => {
            return Err(invalid(format!("config.outputs must be an array of output names, not {}", kind(other))))
        }
    };
    if items.is_empty() {
        return Err(invalid("config.outputs must name at least one output"));
    }
    let mut out = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let path = if v.is_some() { format!("{prefix}[{i}]") } else { prefix.to_string() };
        let name = item.as_str().ok_or_else(|| invalid(format!("{path} must be a string, not {}", kind(item))))?;
        let output = Output::from_name(name).ok_or_else(|| {
            invalid(format!(
                "{path}: unknown output {name:?}; expected a coordinate ({}), dte, mesh_force, separated, \
                 dynamic_factor, contact_loss, or rms, peak_to_peak, max, min or max_abs of a coordinate, dte \
                 or mesh_force, as in rms(dte)",
                COORDINATES.join(", ")
            ))
        })?;
        if out.contains(&output) {
            return Err(invalid(format!("{path}: {name} is listed twice")));
        }
        out.push(output);
    }
    Ok(out)
}

/// `InvalidInput` with a message.
fn invalid(message: impl Into<String>) -> UmbridgeError {
    UmbridgeError::InvalidInput(message.into())
}

/// The parameter's unit for a message, none for a dimensionless one.
fn unit(p: Parameter) -> String {
    match p.unit() {
        "1" => String::new(),
        u => format!(" ({u})"),
    }
}

/// Comma-separated parameter names.
fn names(parameters: &[Parameter]) -> String {
    parameters.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")
}
