//! The served OpenAPI document: the router's document with the maxima that come from the service's limits.
//!
//! The attributes on the handlers and spec types give every rule that does not depend on configuration; the
//! limits (`--max-samples`, `--max-steps`, ...) are written in here, so a service started with tighter limits
//! serves a document that says so. `openapi/openapi.json` is the document for the default limits. Where a limit
//! bounds a product of fields (steps = mesh periods x steps per period), each field gets the largest value the
//! limit still allows for it alone: a larger one is refused whatever the other fields are.

use serde_json::{json, Value};

use crate::jobs::Limits;
use crate::uq::basis::Basis;
use crate::uq::Distribution;

/// The property `name` of the schema at `pointer`; panics when the document lacks it (a renamed field must be
/// renamed here too, which the snapshot test shows at once).
fn property<'v>(doc: &'v mut Value, pointer: &str, name: &str) -> &'v mut Value {
    doc.pointer_mut(&format!("{pointer}/properties/{name}"))
        .unwrap_or_else(|| panic!("the OpenAPI document has no {pointer}/properties/{name}"))
}

/// The alternative of the solver schema whose `method` is `method`.
fn solver<'v>(doc: &'v mut Value, method: &str) -> &'v mut Value {
    let variants = doc
        .pointer_mut("/components/schemas/SolverSpec/oneOf")
        .and_then(Value::as_array_mut)
        .expect("SolverSpec is a oneOf");
    variants
        .iter_mut()
        .find(|v| v.pointer("/properties/method/enum/0") == Some(&json!(method)))
        .unwrap_or_else(|| panic!("SolverSpec has no {method} alternative"))
}

/// The highest PC order whose Galerkin system in one germ fits the limits.
fn highest_pc_order(limits: &Limits) -> u32 {
    (0..=limits.max_pc_order)
        .rev()
        .find(|&order| Basis::size(1, order as usize).saturating_mul(8) <= limits.max_galerkin_size as u128)
        .unwrap_or(0)
}

/// The fewest runs an adaptive solver's initial partition needs: one germ, of the kind that needs fewer.
fn least_adaptive_runs() -> u64 {
    let normal = crate::uq::adaptive::initial_runs(&[Distribution::Normal { mean: 0.0, std: 1.0 }]);
    let uniform = crate::uq::adaptive::initial_runs(&[Distribution::Uniform { low: -1.0, high: 1.0 }]);
    normal.min(uniform)
}

fn apply_limits(doc: &mut Value, limits: &Limits) {
    let spec = "/components/schemas/JobSpec";
    property(doc, spec, "uncertain")["maxItems"] = json!(limits.max_uncertain);
    property(doc, spec, "solvers")["maxItems"] = json!(limits.max_solvers);
    if let Some(d) = doc.pointer_mut(&format!("{spec}/description")) {
        let text = format!(
            "{}\n\nLimits of this service: max_steps {}, max_samples {}, max_sample_steps {}, max_pc_order {}, \
             max_galerkin_size {}, max_collocation_runs {}, max_uncertain {}, max_solvers {}.",
            d.as_str().unwrap_or_default(),
            limits.max_steps,
            limits.max_samples,
            limits.max_sample_steps,
            limits.max_pc_order,
            limits.max_galerkin_size,
            limits.max_collocation_runs,
            limits.max_uncertain,
            limits.max_solvers
        );
        *d = json!(text);
    }

    // Steps per period are at least 2 and mesh periods at least 1.
    let time = "/components/schemas/TimeSpec";
    for (name, most) in [("mesh_periods", limits.max_steps / 2), ("steps_per_period", limits.max_steps)] {
        let field = property(doc, time, name);
        let fixed = field["maximum"].as_f64().expect("a fixed maximum") as u64;
        field["maximum"] = json!(fixed.min(most));
    }

    property(solver(doc, "pc"), "", "order")["maximum"] = json!(highest_pc_order(limits));
    property(solver(doc, "mc"), "", "samples")["maximum"] = json!(limits.max_samples);
    // The validator bounds `replicates` by the sample limit too (a replicate holds at least one sample).
    property(solver(doc, "mc"), "", "replicates")["maximum"] = json!(limits.max_samples);
    let nodes = property(solver(doc, "collocation"), "", "nodes");
    let fixed = nodes["maximum"].as_f64().expect("a fixed maximum") as u64;
    nodes["maximum"] = json!(fixed.min(limits.max_collocation_runs));
    let runs = property(solver(doc, "adaptive"), "", "max_runs");
    runs["minimum"] = json!(least_adaptive_runs());
    runs["maximum"] = json!(limits.max_collocation_runs);
}

/// The served document: `doc` (the router's) with the limits of the service, the pattern of `outputs=`, the
/// server errors every operation can answer, the shape of each event of the event stream, and two corrections
/// of what utoipa writes.
pub fn served(doc: utoipa::openapi::OpenApi, limits: &Limits) -> Value {
    let mut value = serde_json::to_value(&doc).expect("the document serialises");
    apply_limits(&mut value, limits);
    apply_outputs_pattern(&mut value);
    apply_server_errors(&mut value);
    apply_security(&mut value);
    apply_closed_variants(&mut value);
    apply_event_stream(&mut value);
    // Not read back into utoipa's types: they would write the links' field names wrong again.
    apply_link_names(&mut value);
    value
}

/// The values `outputs=` accepts: coordinates separated by commas, spaces and empty items allowed, at least
/// one coordinate (`ResultView::from_query`).
fn outputs_pattern() -> String {
    let name = format!("({})", crate::model::OUTPUTS.join("|"));
    format!("^[ ,]*{name}( *,[ ,]*{name})*[ ,]*$")
}

fn apply_outputs_pattern(doc: &mut Value) {
    let pattern = outputs_pattern();
    for path in ["/v1/jobs/{id}/result", "/v1/jobs/{id}/result.csv"] {
        let pointer = format!("/paths/{}/get/parameters", path.replace('~', "~0").replace('/', "~1"));
        let params = doc.pointer_mut(&pointer).and_then(Value::as_array_mut).expect("result routes have parameters");
        let outputs = params.iter_mut().find(|p| p["name"] == "outputs").expect("an outputs parameter");
        outputs["schema"]["pattern"] = json!(pattern);
    }
}

/// Adds to every operation the 500 a panic or an internal fault answers, and to those that read the store the
/// 503 its outage answers (with Retry-After), unless the operation documents them already.
fn apply_server_errors(doc: &mut Value) {
    let problem = json!({ "application/problem+json": { "schema": { "$ref": "#/components/schemas/Problem" } } });
    let Some(paths) = doc.pointer_mut("/paths").and_then(Value::as_object_mut) else { return };
    for (path, item) in paths.iter_mut() {
        let reads_store = path.starts_with("/v1/jobs") || path == "/healthz" || path == "/metrics";
        let Some(operations) = item.as_object_mut() else { continue };
        for operation in operations.values_mut() {
            let Some(responses) = operation.get_mut("responses").and_then(Value::as_object_mut) else { continue };
            responses.entry("500").or_insert_with(
                || json!({ "description": "An internal fault; the cause is logged", "content": problem.clone() }),
            );
            if reads_store {
                responses.entry("503").or_insert_with(|| {
                    json!({
                        "description": "The database does not answer; see Retry-After",
                        "headers": { "Retry-After": { "schema": { "type": "string" }, "description": "Seconds" } },
                        "content": problem.clone()
                    })
                });
            }
        }
    }
}

/// The token of `--auth token` (docs/API.md, "Who may do what"): the security schemes, and on every `/v1`
/// route and `/metrics` the requirement and its refusals: 401 (with the challenge), 429 for an address past its
/// failed-authentication limit, 403 where a role may lack the right.
fn apply_security(doc: &mut Value) {
    let problem = json!({ "application/problem+json": { "schema": { "$ref": "#/components/schemas/Problem" } } });
    doc["components"]["securitySchemes"] = json!({
        "bearer": { "type": "http", "scheme": "bearer",
            "description": "A token from `gearuq token create` (under `serve --auth token`; `--auth none` needs none)" },
        "basic": { "type": "http", "scheme": "basic",
            "description": "The same token as the password of HTTP Basic auth (any user name)" }
    });
    let Some(paths) = doc.pointer_mut("/paths").and_then(Value::as_object_mut) else { return };
    for (path, item) in paths.iter_mut() {
        if !(path.starts_with("/v1/") || path == "/metrics") {
            continue;
        }
        let Some(operations) = item.as_object_mut() else { continue };
        for (method, operation) in operations.iter_mut() {
            let writes = method == "post" || method == "delete";
            operation["security"] = json!([{ "bearer": [] }, { "basic": [] }]);
            let Some(responses) = operation.get_mut("responses").and_then(Value::as_object_mut) else { continue };
            responses.entry("401").or_insert_with(|| {
                json!({
                    "description": "No token, or a malformed, unknown, revoked or expired one",
                    "headers": { "WWW-Authenticate": { "schema": { "type": "string" }, "description": "Bearer realm=\"gearuq\"" } },
                    "content": problem.clone()
                })
            });
            if writes || path == "/metrics" {
                responses.entry("403").or_insert_with(|| {
                    let need = if writes { "the submitter or admin role" } else { "the admin role" };
                    json!({ "description": format!("The token's role lacks the right: this needs {need}"), "content": problem.clone() })
                });
            }
            responses.entry("429").or_insert_with(|| {
                json!({
                    "description": "Too many failed authentications from this address; see Retry-After",
                    "headers": { "Retry-After": { "schema": { "type": "string" }, "description": "Seconds" } },
                    "content": problem.clone()
                })
            });
        }
    }
}

/// The solver alternatives refuse unknown fields, as `deny_unknown_fields` (and the validator) do; utoipa
/// leaves a tagged enum's alternatives open. (Distributions are built closed by `jobs::schema`.)
fn apply_closed_variants(doc: &mut Value) {
    let variants = doc.pointer_mut("/components/schemas/SolverSpec/oneOf").and_then(Value::as_array_mut);
    for variant in variants.expect("SolverSpec is a oneOf") {
        variant["additionalProperties"] = json!(false);
    }
}

/// OpenAPI spells a link's target `operationId` (`operationRef`); utoipa 5 writes the Rust field names.
fn apply_link_names(doc: &mut Value) {
    let Some(paths) = doc.pointer_mut("/paths").and_then(Value::as_object_mut) else { return };
    let operations = paths.values_mut().filter_map(Value::as_object_mut).flat_map(|item| item.values_mut());
    let responses = operations.filter_map(|op| op.get_mut("responses").and_then(Value::as_object_mut));
    for links in responses.flat_map(|r| r.values_mut()).filter_map(|r| r.get_mut("links")) {
        for link in links.as_object_mut().into_iter().flat_map(|l| l.values_mut()).filter_map(Value::as_object_mut) {
            for (from, to) in [("operation_id", "operationId"), ("operation_ref", "operationRef")] {
                if let Some(v) = link.remove(from) {
                    link.insert(to.to_string(), v);
                }
            }
        }
    }
}

/// The event stream's schema describes each event, as OpenAPI 3.2's `itemSchema` does and as SSE-aware tools
/// read it: an `event` name, and `data` holding a [`JobEvent`](super::handlers::JobEvent) as JSON text.
fn apply_event_stream(doc: &mut Value) {
    let pointer = "/paths/~1v1~1jobs~1{id}~1events/get/responses/200/content/text~1event-stream/schema";
    let schema = doc.pointer_mut(pointer).expect("the events route streams text/event-stream");
    *schema = json!({
        "type": "object",
        "description": "One event: `status` when the status changes (first, and last when the job ends), \
                        `progress` when only the progress does; comments keep the connection alive.",
        "required": ["event", "data"],
        "properties": {
            "event": { "type": "string", "enum": ["status", "progress"] },
            "data": {
                "type": "string",
                "contentMediaType": "application/json",
                "contentSchema": { "$ref": "#/components/schemas/JobEvent" }
            }
        }
    });
}
