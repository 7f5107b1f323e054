//! A table of malformed requests: each gets a 4xx problem+json naming the field, and the server keeps serving.

use crate::common::{config, small_spec, TestServer};
use serde_json::{json, Value};

/// One malformed request and what it must get.
struct Case {
    name: &'static str,
    method: &'static str,
    path: String,
    content_type: Option<&'static str>,
    body: Vec<u8>,
    headers: Vec<(&'static str, String)>,
    status: u16,
    /// A path in `errors` that must be present (`""` for the document as a whole), or None to skip.
    field: Option<&'static str>,
}

fn spec_case(name: &'static str, edit: impl FnOnce(&mut Value), field: &'static str) -> Case {
    let mut spec = small_spec(1);
    edit(&mut spec);
    raw_case(name, serde_json::to_vec(&spec).unwrap(), 422, Some(field))
}

fn raw_case(name: &'static str, body: impl Into<Vec<u8>>, status: u16, field: Option<&'static str>) -> Case {
    Case {
        name,
        method: "POST",
        path: "/v1/jobs".into(),
        content_type: Some("application/json"),
        body: body.into(),
        headers: vec![],
        status,
        field,
    }
}

fn get_case(name: &'static str, path: &str, status: u16, field: Option<&'static str>) -> Case {
    Case {
        name,
        method: "GET",
        path: path.to_string(),
        content_type: None,
        body: vec![],
        headers: vec![],
        status,
        field,
    }
}

const BODY_LIMIT: usize = 64 * 1024;
const SOME_ID: &str = "0190a0a0-0000-7000-8000-000000000000";

fn cases() -> Vec<Case> {
    let valid = serde_json::to_string(&small_spec(1)).unwrap();
    let mut cases = vec![
        spec_case("order of the wrong type", |s| s["solvers"][0]["order"] = json!("two"), "solvers[0].order"),
        spec_case(
            "negative backlash",
            |s| s["model"] = json!({ "mesh_contact": "backlash", "backlash": -1e-4 }),
            "model.backlash",
        ),
        spec_case("backlash with the linear mesh", |s| s["model"] = json!({ "backlash": 1e-4 }), "model.backlash"),
        spec_case("unknown mesh contact", |s| s["model"] = json!({ "mesh_contact": "soft" }), "model.mesh_contact"),
        spec_case("pc with backlash", |s| s["model"] = json!({ "mesh_contact": "backlash" }), "solvers[0].method"),
        spec_case("negative order", |s| s["solvers"][0]["order"] = json!(-1), "solvers[0].order"),
        spec_case("absurd order", |s| s["solvers"][0]["order"] = json!(1000), "solvers[0].order"),
        spec_case("fractional order", |s| s["solvers"][0]["order"] = json!(2.5), "solvers[0].order"),
        spec_case("zero samples", |s| s["solvers"][1]["samples"] = json!(0), "solvers[1].samples"),
        spec_case("negative samples", |s| s["solvers"][1]["samples"] = json!(-5), "solvers[1].samples"),
        spec_case("absurd samples", |s| s["solvers"][1]["samples"] = json!(1e12), "solvers[1].samples"),
        spec_case("seed of the wrong type", |s| s["solvers"][1]["seed"] = json!("x"), "solvers[1].seed"),
        spec_case("empty solver list", |s| s["solvers"] = json!([]), "solvers"),
        spec_case("no solvers", |s| drop(s.as_object_mut().unwrap().remove("solvers")), "solvers"),
        spec_case("solvers not a list", |s| s["solvers"] = json!("pc"), "solvers"),
        spec_case("unknown method", |s| s["solvers"][0]["method"] = json!("magic"), "solvers[0].method"),
        spec_case("solver without method", |s| s["solvers"][0] = json!({"order": 2}), "solvers[0].method"),
        spec_case(
            "duplicate labels",
            |s| s["solvers"] = json!([{"method": "pc", "order": 2, "label": "a"}, {"method": "mc", "samples": 10, "seed": 1, "label": "a"}]),
            "solvers[1].label",
        ),
        spec_case("unknown solver field", |s| s["solvers"][0]["extra"] = json!(1), "solvers[0].extra"),
        spec_case(
            "zero collocation nodes",
            |s| s["solvers"][0] = json!({"method": "collocation", "nodes": 0}),
            "solvers[0].nodes",
        ),
        spec_case(
            "absurd collocation nodes",
            |s| s["solvers"][0] = json!({"method": "collocation", "nodes": 100000}),
            "solvers[0].nodes",
        ),
        spec_case("no uncertain", |s| drop(s.as_object_mut().unwrap().remove("uncertain")), "uncertain"),
        spec_case("empty uncertain", |s| s["uncertain"] = json!([]), "uncertain"),
        spec_case(
            "unknown uncertain parameter",
            |s| s["uncertain"][0]["parameter"] = json!("nope"),
            "uncertain[0].parameter",
        ),
        spec_case(
            "parameter of the wrong type",
            |s| s["uncertain"][0]["parameter"] = json!(5),
            "uncertain[0].parameter",
        ),
        spec_case("zero std", |s| s["uncertain"][0]["distribution"]["std"] = json!(0), "uncertain[0].distribution.std"),
        spec_case(
            "negative std",
            |s| s["uncertain"][0]["distribution"]["std"] = json!(-0.1),
            "uncertain[0].distribution.std",
        ),
        spec_case(
            "std of the wrong type",
            |s| s["uncertain"][0]["distribution"]["std"] = json!("big"),
            "uncertain[0].distribution.std",
        ),
        spec_case(
            "uniform low above high",
            |s| s["uncertain"][0]["distribution"] = json!({"kind": "uniform", "low": 1.2, "high": 0.8}),
            "uncertain[0].distribution.high",
        ),
        spec_case(
            "uniform low equal to high",
            |s| s["uncertain"][0]["distribution"] = json!({"kind": "uniform", "low": 1.0, "high": 1.0}),
            "uncertain[0].distribution.high",
        ),
        spec_case(
            "unknown distribution",
            |s| s["uncertain"][0]["distribution"]["kind"] = json!("cauchy"),
            "uncertain[0].distribution.kind",
        ),
        spec_case(
            "no distribution",
            |s| drop(s["uncertain"][0].as_object_mut().unwrap().remove("distribution")),
            "uncertain[0].distribution",
        ),
        spec_case(
            "parameter listed twice",
            |s| {
                let u = s["uncertain"][0].clone();
                s["uncertain"].as_array_mut().unwrap().push(u);
            },
            "uncertain[1].parameter",
        ),
        spec_case("unknown model parameter", |s| s["model"] = json!({"nope": 1}), "model.nope"),
        spec_case("model value of the wrong type", |s| s["model"] = json!({"density": "heavy"}), "model.density"),
        spec_case("negative density", |s| s["model"] = json!({"density": -1}), "model.density"),
        spec_case("model not an object", |s| s["model"] = json!([]), "model"),
        spec_case("zero mesh periods", |s| s["time"]["mesh_periods"] = json!(0), "time.mesh_periods"),
        spec_case("negative steps", |s| s["time"]["steps_per_period"] = json!(-10), "time.steps_per_period"),
        spec_case("too many steps", |s| s["time"] = json!({"mesh_periods": 100000, "steps_per_period": 1000}), "time"),
        spec_case("unknown time field", |s| s["time"]["extra"] = json!(1), "time.extra"),
        spec_case("unknown output", |s| s["outputs"] = json!(["z9"]), "outputs[0]"),
        spec_case("empty outputs", |s| s["outputs"] = json!([]), "outputs"),
        spec_case("output listed twice", |s| s["outputs"] = json!(["x1", "x1"]), "outputs[1]"),
        spec_case(
            "a statistic of the separated indicator (contact_loss is that quantity)",
            |s| s["quantities"] = json!([{ "output": "separated", "statistic": "max" }]),
            "quantities[0].output",
        ),
        spec_case("unknown top-level field", |s| s["colour"] = json!("red"), "colour"),
        spec_case("unknown preset", |s| s["preset"] = json!("other"), "preset"),
        spec_case("over-long name", |s| s["name"] = json!("n".repeat(300)), "name"),
        raw_case("a JSON array", "[]", 422, Some("")),
        raw_case("a JSON number", "42", 422, Some("")),
        raw_case("NaN literal", valid.replace("0.05", "NaN"), 422, Some("")),
        raw_case("Infinity literal", valid.replace("0.05", "Infinity"), 422, Some("")),
        raw_case("number out of range", valid.replace("0.05", "1e999"), 422, Some("")),
        raw_case("not JSON", "hello", 422, Some("")),
        raw_case("truncated JSON", "{\"solvers\": [", 422, Some("")),
        raw_case("deep nesting", format!("{}{}", "[".repeat(5000), "]".repeat(5000)), 422, Some("")),
        raw_case("empty body", "", 422, Some("")),
        raw_case("over-long body", format!("{{\"name\": \"{}\"}}", "x".repeat(BODY_LIMIT + 10)), 413, None),
        Case { content_type: Some("text/plain"), ..raw_case("wrong content type", valid.clone(), 415, None) },
        Case {
            content_type: Some("application/x-www-form-urlencoded"),
            ..raw_case("form content type (curl -d)", valid.clone(), 415, None)
        },
        Case { content_type: Some("application/xml"), ..raw_case("XML content type", valid.clone(), 415, None) },
        Case {
            headers: vec![("Idempotency-Key", "k".repeat(300))],
            ..raw_case("over-long idempotency key", valid.clone(), 400, Some("Idempotency-Key"))
        },
        get_case("job id not a UUID", "/v1/jobs/not-a-uuid", 404, Some("id")),
        get_case("result of a non-UUID", "/v1/jobs/123/result", 404, Some("id")),
        get_case("events of a non-UUID", "/v1/jobs/zzz/events", 404, Some("id")),
        get_case("csv of a non-UUID", "/v1/jobs/zzz/result.csv", 404, Some("id")),
        get_case("max_points zero", &format!("/v1/jobs/{SOME_ID}/result?max_points=0"), 400, Some("max_points")),
        get_case(
            "max_points not a number",
            &format!("/v1/jobs/{SOME_ID}/result?max_points=abc"),
            400,
            Some("max_points"),
        ),
        get_case("max_points negative", &format!("/v1/jobs/{SOME_ID}/result?max_points=-1"), 400, Some("max_points")),
        get_case("unknown output in query", &format!("/v1/jobs/{SOME_ID}/result?outputs=zz"), 400, Some("outputs")),
        get_case("unknown result query parameter", &format!("/v1/jobs/{SOME_ID}/result?bogus=1"), 400, Some("bogus")),
        get_case("list limit zero", "/v1/jobs?limit=0", 400, Some("limit")),
        get_case("list limit not a number", "/v1/jobs?limit=abc", 400, Some("limit")),
        get_case("list limit too large", "/v1/jobs?limit=100000", 400, Some("limit")),
        get_case("list cursor not a UUID", "/v1/jobs?cursor=xyz", 400, Some("cursor")),
        get_case("list unknown status", "/v1/jobs?status=done", 400, Some("status")),
    ];
    cases.push(Case { method: "POST", ..get_case("cancel of a non-UUID", "/v1/jobs/zzz/cancel", 404, Some("id")) });
    cases
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_requests_get_4xx_problem_json_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(0);
    c.body_limit = BODY_LIMIT;
    let server = TestServer::start(c).await;
    let cases = cases();
    assert!(cases.len() >= 40, "only {} cases", cases.len());
    let mut failures = Vec::new();
    for case in &cases {
        let method = reqwest::Method::from_bytes(case.method.as_bytes()).unwrap();
        let mut req = server.client.request(method, server.url(&case.path)).body(case.body.clone());
        if let Some(ct) = case.content_type {
            req = req.header("content-type", ct);
        }
        for (k, v) in &case.headers {
            req = req.header(*k, v);
        }
        let r = req.send().await.unwrap();
        let status = r.status().as_u16();
        let ct = r.headers().get("content-type").and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
        let body: Value = r.json().await.unwrap_or(Value::Null);
        let mut wrong = Vec::new();
        if status != case.status {
            wrong.push(format!("status {status}, wanted {}", case.status));
        }
        if ct != "application/problem+json" {
            wrong.push(format!("content type {ct:?}"));
        }
        if body["status"] != status
            || !body["type"].is_string()
            || !body["title"].is_string()
            || !body["detail"].is_string()
        {
            wrong.push("not a problem document".to_string());
        }
        if let Some(field) = case.field {
            let named = body["errors"].as_array().is_some_and(|e| e.iter().any(|e| e["path"] == field));
            if !named {
                wrong.push(format!("errors do not name {field:?}"));
            }
        }
        if !wrong.is_empty() {
            failures.push(format!("{}: {} — {body}", case.name, wrong.join("; ")));
        }
    }
    assert!(failures.is_empty(), "{} of {} cases wrong:\n{}", failures.len(), cases.len(), failures.join("\n"));

    // Still serving.
    let (status, _) = server.get_json("/healthz").await;
    assert_eq!(status, 200);
    server.submit_ok(&small_spec(1)).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_without_content_type_is_taken_as_json() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("jobs.db"));
    c.workers = Some(0);
    let server = TestServer::start(c).await;
    let body = serde_json::to_vec(&small_spec(1)).unwrap();
    let r = server.client.post(server.url("/v1/jobs")).body(body).send().await.unwrap();
    assert_eq!(r.status(), 202);
    server.stop().await;
}
