//! OpenAPI schemas of the spec fields whose rules come from tables (presets, parameters and their domains,
//! coordinates) rather than from one attribute: built from the same tables the validator reads, so the
//! document names exactly what the validator accepts.

use serde_json::json;
use utoipa::openapi::schema::{AdditionalProperties, ArrayBuilder, ObjectBuilder, OneOfBuilder, Schema, Type};
use utoipa::openapi::RefOr;

use super::validate::PRESETS;
use crate::model::{Domain, Parameter, Variability, OUTPUTS};
use crate::uq::qoi::Statistic;

/// An object schema that refuses unknown fields (the validator names each unknown field).
fn closed_object() -> ObjectBuilder {
    ObjectBuilder::new().schema_type(Type::Object).additional_properties(Some(AdditionalProperties::FreeForm(false)))
}

/// A number schema bounded as `domain` bounds a parameter's values.
fn in_domain(domain: Domain) -> ObjectBuilder {
    let number = ObjectBuilder::new().schema_type(Type::Number);
    match domain {
        Domain::Positive => number.exclusive_minimum(Some(0.0)),
        Domain::NonNegative => number.minimum(Some(0.0)),
        Domain::Open(lo, hi) => number.exclusive_minimum(Some(lo)).exclusive_maximum(Some(hi)),
        Domain::Integer(min) => ObjectBuilder::new().schema_type(Type::Integer).minimum(Some(min as f64)),
    }
}

/// `preset`: one of the presets.
pub fn preset() -> impl Into<RefOr<Schema>> {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(PRESETS.iter().copied()))
        .default(Some(json!(PRESETS[0])))
        .description(Some("The preset whose values the model starts from (`guerine2015`, also when left out)."))
}

/// `model`: an object with one optional number per parameter, in its domain.
pub fn model() -> impl Into<RefOr<Schema>> {
    let mut object = closed_object().description(Some(
        "Overrides of preset values, by the API names of docs/MODEL.md (GET /v1/presets/guerine2015 lists them \
         with units), each in its parameter's domain; none when left out.",
    ));
    for &p in Parameter::ALL {
        let description = format!("{} ({})", p.description(), p.unit());
        object = object.property(p.name(), in_domain(p.domain()).description(Some(description)));
    }
    let contact = ObjectBuilder::new().schema_type(Type::String).enum_values(Some(["linear", "backlash"])).description(
        Some("The mesh's contact model: `linear` (the paper's, when left out) or `backlash` (teeth that separate)."),
    );
    let backlash = ObjectBuilder::new()
        .schema_type(Type::Number)
        .exclusive_minimum(Some(0.0))
        .maximum(Some(super::spec::MAX_BACKLASH))
        .description(Some(
            "The backlash mesh's total clearance along the line of action (m; 1e-4 when left out with \
             `mesh_contact` = `backlash`); only with `mesh_contact` = `backlash`.",
        ));
    object.property("mesh_contact", contact).property("backlash", backlash)
}

/// `outputs`: output names (coordinates, `dte`, `mesh_force`, `separated`), at least one, each once.
pub fn outputs() -> impl Into<RefOr<Schema>> {
    ArrayBuilder::new()
        .items(ObjectBuilder::new().schema_type(Type::String).enum_values(Some(OUTPUTS)))
        .min_items(Some(1))
        .unique_items(true)
        .description(Some(
            "Outputs to report, each once: coordinates, `dte`, `mesh_force`, `separated` (1 where the mesh deflection \
             is negative, so its mean is the probability that the teeth are apart); reported in the order of Q, then \
             `dte`, `mesh_force` and `separated` (the eight coordinates when left out).",
        ))
}

/// `probabilities`: the quantiles' probabilities, each strictly between 0 and 1 (the validator's rule).
pub fn probabilities() -> impl Into<RefOr<Schema>> {
    ArrayBuilder::new().items(in_domain(Domain::Open(0.0, 1.0))).min_items(Some(1)).max_items(Some(99)).description(
        Some(
            "Probabilities of the quantiles reported, each in (0, 1) (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99 when \
             left out; filled in only when there are quantities).",
        ),
    )
}

/// `correlation`: rows of correlations, each in [-1, 1] (the validator's rule of one entry; the shape, the unit
/// diagonal, symmetry and positive definiteness join entries, and no schema states them).
pub fn correlation() -> impl Into<RefOr<Schema>> {
    let entry = ObjectBuilder::new().schema_type(Type::Number).minimum(Some(-1.0)).maximum(Some(1.0));
    ArrayBuilder::new().items(ArrayBuilder::new().items(entry)).description(Some(
        "The correlation matrix of the uncertain parameters' normal scores, in `uncertain` order (a Gaussian \
         copula): symmetric, unit diagonal, positive definite. Every germ is then Gaussian. None when left out.",
    ))
}

/// The quantities' own outputs, which take no statistic: `dynamic_factor` and `contact_loss`.
pub const QUANTITY_ONLY: [&str; 2] = ["dynamic_factor", "contact_loss"];

/// The outputs no quantity takes a statistic of: the `separated` indicator, whose share of a window's steps is
/// `contact_loss`.
pub const NOT_QUANTITIES: [&str; 1] = ["separated"];

/// The names a quantity's `output` may take: the outputs but [`NOT_QUANTITIES`], then [`QUANTITY_ONLY`].
pub fn quantity_outputs() -> impl Iterator<Item = &'static str> {
    OUTPUTS.iter().filter(|o| !NOT_QUANTITIES.contains(o)).chain(&QUANTITY_ONLY).copied()
}

/// `quantities[].output`.
pub fn quantity_output() -> impl Into<RefOr<Schema>> {
    ObjectBuilder::new().schema_type(Type::String).enum_values(Some(quantity_outputs())).description(Some(
        "A coordinate, `dte`, `mesh_force`, `dynamic_factor` or `contact_loss` (not `separated`: the share of \
             the window's steps with the teeth apart is `contact_loss`).",
    ))
}

/// The statistics a quantity may take of a series.
pub const STATISTICS: [Statistic; 5] =
    [Statistic::Rms, Statistic::PeakToPeak, Statistic::Max, Statistic::Min, Statistic::MaxAbs];

/// `quantities[].statistic`.
pub fn statistic() -> impl Into<RefOr<Schema>> {
    ObjectBuilder::new().schema_type(Type::String).enum_values(Some(STATISTICS.iter().map(|s| s.name()))).description(
        Some("`rms`, `peak_to_peak`, `max`, `min` or `max_abs`; required for a series output, refused for `dynamic_factor` and `contact_loss`."),
    )
}

/// A number schema bounded by the closure of `domain` (a gamma's `low` may be the domain's open end).
fn in_closed_domain(domain: Domain) -> ObjectBuilder {
    let number = ObjectBuilder::new().schema_type(Type::Number);
    match domain {
        Domain::Positive | Domain::NonNegative => number.minimum(Some(0.0)),
        Domain::Open(lo, hi) => number.minimum(Some(lo)).exclusive_maximum(Some(hi)),
        Domain::Integer(min) => ObjectBuilder::new().schema_type(Type::Integer).minimum(Some(min as f64)),
    }
}

/// A number greater than 0.
fn positive() -> ObjectBuilder {
    ObjectBuilder::new().schema_type(Type::Number).exclusive_minimum(Some(0.0))
}

/// The distributions a parameter of `domain` may have: each bound (and a normal's mean) inside the domain.
fn distribution(domain: Domain) -> OneOfBuilder {
    let kind = |name: &str| ObjectBuilder::new().schema_type(Type::String).enum_values(Some([name.to_string()]));
    let with = |description: &str, name: &str, fields: Vec<(&str, ObjectBuilder, bool)>| {
        let mut object = closed_object().description(Some(description.to_string())).property("kind", kind(name));
        object = object.required("kind");
        for (field, schema, required) in fields {
            object = object.property(field, schema);
            if required {
                object = object.required(field);
            }
        }
        object
    };
    let lognormal = with(
        "Log-normal, mean and std of the parameter itself (mean > 0); its quantiles at normal scores +/- 5 must \
         stay inside the domain. A Gaussian germ.",
        "lognormal",
        vec![("mean", in_domain(domain).exclusive_minimum(Some(0.0)), true), ("std", positive(), true)],
    );
    let truncated = with(
        "A normal (the parent's mean and std) truncated to [low, high], low < high inside the domain, keeping at \
         least 1e-12 of the parent's probability. A uniform germ through the inverse CDF.",
        "truncated_normal",
        vec![
            ("mean", ObjectBuilder::new().schema_type(Type::Number), true),
            ("std", positive(), true),
            ("low", in_domain(domain), true),
            ("high", in_domain(domain), true),
        ],
    );
    let beta = with(
        "Beta on [low, high], low < high inside the domain: density proportional to (x - low)^(alpha - 1) \
         (high - x)^(beta - 1). A Jacobi germ.",
        "beta",
        vec![
            ("alpha", positive(), true),
            ("beta", positive(), true),
            ("low", in_domain(domain), true),
            ("high", in_domain(domain), true),
        ],
    );
    let gamma = with(
        "Gamma: low + scale g, g ~ Gamma(shape, 1) (low 0 when left out); its quantile at normal score 5 must stay \
         inside the domain. A Laguerre germ.",
        "gamma",
        vec![("shape", positive(), true), ("scale", positive(), true), ("low", in_closed_domain(domain), false)],
    );
    let triangular = with(
        "Triangular on [low, high], low < high inside the domain, peak at mode in [low, high]. A uniform germ \
         through the inverse CDF.",
        "triangular",
        vec![("low", in_domain(domain), true), ("mode", in_domain(domain), true), ("high", in_domain(domain), true)],
    );
    let normal = closed_object()
        .description(Some("Gaussian; mean +/- 5 std must stay inside the parameter's domain."))
        .property("kind", kind("normal"))
        .property("mean", in_domain(domain))
        .property("std", ObjectBuilder::new().schema_type(Type::Number).exclusive_minimum(Some(0.0)))
        .required("kind")
        .required("mean")
        .required("std");
    let uniform = closed_object()
        .description(Some("Uniform on [low, high], low < high."))
        .property("kind", kind("uniform"))
        .property("low", in_domain(domain))
        .property("high", in_domain(domain))
        .required("kind")
        .required("low")
        .required("high");
    OneOfBuilder::new()
        .item(normal)
        .item(uniform)
        .item(lognormal)
        .item(truncated)
        .item(beta)
        .item(gamma)
        .item(triangular)
}

/// `uncertain`: at least one `{ parameter, distribution }`, one alternative per domain so that each
/// parameter's distribution is bounded by its own domain. Parameters fixed by the grid or the tooth counts are
/// not listed.
pub fn uncertain() -> impl Into<RefOr<Schema>> {
    let mut groups: Vec<(Domain, Vec<&'static str>)> = Vec::new();
    for &p in Parameter::ALL {
        if let Variability::Uncertain { .. } = p.variability() {
            match groups.iter_mut().find(|(d, _)| *d == p.domain()) {
                Some((_, names)) => names.push(p.name()),
                None => groups.push((p.domain(), vec![p.name()])),
            }
        }
    }
    let mut items = OneOfBuilder::new();
    for (domain, names) in groups {
        items = items.item(
            closed_object()
                .property("parameter", ObjectBuilder::new().schema_type(Type::String).enum_values(Some(names)))
                .property("distribution", distribution(domain))
                .required("parameter")
                .required("distribution"),
        );
    }
    ArrayBuilder::new()
        .items(items)
        .min_items(Some(1))
        .description(Some("The uncertain parameters, each once, with its distribution in the parameter's own units."))
}
