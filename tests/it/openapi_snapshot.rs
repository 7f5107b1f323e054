//! `openapi/openapi.json` is the generated document, checked in so reviewers see API changes in diffs.
//! Regenerate with `UPDATE_OPENAPI=1 cargo test --test it openapi_snapshot`.

#[test]
fn checked_in_openapi_document_matches_the_router() {
    let doc = gearuq::api::openapi();
    let json = serde_json::to_string_pretty(&doc).unwrap() + "\n";
    let value: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(value["openapi"], "3.1.0");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("openapi/openapi.json");
    if std::env::var_os("UPDATE_OPENAPI").is_some() {
        std::fs::write(&path, &json).unwrap();
    }
    let stored = std::fs::read_to_string(&path).expect("openapi/openapi.json exists (UPDATE_OPENAPI=1 to write it)");
    assert!(
        stored == json,
        "openapi/openapi.json is stale: run UPDATE_OPENAPI=1 cargo test --test it openapi_snapshot"
    );
}

/// Every bound the document states is the validator's: a spec at the bound is accepted, one past it refused
/// (with the default limits, those of the checked-in document). A bound that drifts from the validator fails
/// here rather than in the fuzzer.
#[test]
fn document_bounds_are_the_validators() {
    use serde_json::{json, Value};
    let doc = gearuq::api::openapi();
    let limits = gearuq::jobs::Limits::default();
    let schemas = &doc["components"]["schemas"];
    let solver = |method: &str| -> Value {
        schemas["SolverSpec"]["oneOf"]
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["properties"]["method"]["enum"][0] == method)
            .unwrap()["properties"]
            .clone()
    };
    let base = || {
        json!({
            "time": { "mesh_periods": 1, "steps_per_period": 2 },
            // A uniform germ: the adaptive solver's least run budget in one germ is a uniform one's.
            "uncertain": [{ "parameter": "wheel_radius", "distribution": { "kind": "uniform", "low": 0.9, "high": 1.1 } }],
            "solvers": [{ "method": "pc", "order": 1 }]
        })
    };
    let accepts = |spec: &Value| gearuq::jobs::validate_value(spec, &limits).is_ok();
    // (what, the field's schema, where it sits in a spec, a value past the bound of the same kind)
    let bound = |schema: &Value, key: &str| schema[key].as_f64().unwrap_or_else(|| panic!("{key} in {schema}"));
    let check = |what: &str, schema: &Value, set: &dyn Fn(&mut Value, Value)| {
        for (key, past) in [("minimum", -1.0), ("maximum", 1.0)] {
            if schema.get(key).is_none() {
                continue;
            }
            let at = bound(schema, key);
            let step = if schema["type"] == "integer" { past } else { past * at.abs().max(1e-300) * 1e-6 };
            let value = |x: f64| if schema["type"] == "integer" { json!(x as u64) } else { json!(x) };
            let mut spec = base();
            set(&mut spec, value(at));
            assert!(accepts(&spec), "{what} = {key} {at} is refused: {spec}");
            if schema["type"] == "integer" && at + step < 0.0 {
                continue; // below 0 is not a whole number at all
            }
            let mut spec = base();
            set(&mut spec, value(at + step));
            assert!(!accepts(&spec), "{what} past its {key} {at} is accepted: {spec}");
        }
    };
    let time = &schemas["TimeSpec"]["properties"];
    check("mesh_periods", &time["mesh_periods"], &|s, v| s["time"]["mesh_periods"] = v);
    check("steps_per_period", &time["steps_per_period"], &|s, v| {
        s["time"] = json!({ "mesh_periods": 1, "steps_per_period": v })
    });
    let solver_field = |method: &'static str, field: &'static str| {
        move |s: &mut Value, v: Value| {
            let mut solver = json!({ "method": method, "order": 1, "samples": 2, "nodes": 1 });
            solver.as_object_mut().unwrap().retain(|k, _| match method {
                "pc" => k == "method" || k == "order",
                "mc" => k == "method" || k == "samples",
                "collocation" => k == "method" || k == "nodes",
                _ => k == "method",
            });
            solver[field] = v;
            s["solvers"] = json!([solver]);
        }
    };
    for (method, fields) in [
        ("pc", &["order"][..]),
        ("mc", &["samples"][..]),
        ("collocation", &["nodes"][..]),
        ("adaptive", &["tolerance", "max_runs"][..]),
        ("stability", &["points", "sigmas"][..]),
    ] {
        for &field in fields {
            check(&format!("{method}.{field}"), &solver(method)[field], &solver_field(method, field));
        }
    }
    // Exclusive minima of 0, lengths, counts and names.
    let mut spec = base();
    spec["solvers"] = json!([{ "method": "stability", "sigmas": 0 }]);
    assert!(!accepts(&spec));
    spec["solvers"] = json!([{ "method": "stability", "sigmas": 1e-300 }]);
    assert!(accepts(&spec));
    for (len, ok) in [(64, true), (65, false), (0, false)] {
        let mut spec = base();
        spec["solvers"][0]["label"] = json!("l".repeat(len));
        assert_eq!(accepts(&spec), ok, "label of {len}");
    }
    assert_eq!(solver("pc")["label"]["maxLength"], 64);
    assert_eq!(schemas["JobSpec"]["properties"]["name"]["maxLength"], 200);
    for (len, ok) in [(200, true), (201, false)] {
        let mut spec = base();
        spec["name"] = json!("n".repeat(len));
        assert_eq!(accepts(&spec), ok, "name of {len}");
    }
    assert_eq!(schemas["JobSpec"]["properties"]["solvers"]["maxItems"], limits.max_solvers);
    assert_eq!(schemas["JobSpec"]["properties"]["uncertain"]["maxItems"], limits.max_uncertain);
    // Every parameter the document lets be uncertain may be, with a distribution its schema allows; every
    // model property is a parameter.
    let groups = schemas["JobSpec"]["properties"]["uncertain"]["items"]["oneOf"].as_array().unwrap();
    let mut uncertain = 0;
    for group in groups {
        let mean = &group["properties"]["distribution"]["oneOf"][0]["properties"]["mean"];
        let at = mean.get("exclusiveMinimum").and_then(Value::as_f64).or(mean["minimum"].as_f64()).unwrap();
        for name in group["properties"]["parameter"]["enum"].as_array().unwrap() {
            let mut spec = base();
            spec["uncertain"] = json!([{ "parameter": name, "distribution": { "kind": "uniform", "low": at + 0.5, "high": at + 1.0 } }]);
            assert!(accepts(&spec), "{name} may be uncertain: {spec}");
            uncertain += 1;
        }
    }
    assert!(uncertain >= 10);
    let preset = gearuq::model::ParameterSet::guerine2015();
    let model = schemas["JobSpec"]["properties"]["model"]["properties"].as_object().unwrap();
    // Every parameter, and the mesh's contact model.
    assert_eq!(model.len(), gearuq::model::Parameter::ALL.len() + 2);
    for (p, value) in preset.iter() {
        let mut spec = base();
        spec["model"] = json!({ p.name(): value });
        assert!(model.contains_key(p.name()) && accepts(&spec), "{}", p.name());
    }
    assert_eq!(model["mesh_contact"]["enum"], json!(["linear", "backlash"]));
    assert_eq!(model["backlash"]["exclusiveMinimum"], 0.0);
    let most = model["backlash"]["maximum"].as_f64().unwrap();
    for (backlash, ok) in [(most, true), (most * 1.01, false), (0.0, false)] {
        let mut spec = base();
        spec["model"] = json!({ "mesh_contact": "backlash", "backlash": backlash });
        spec["solvers"] = json!([{ "method": "mc", "samples": 2 }]);
        assert_eq!(accepts(&spec), ok, "backlash {backlash}");
    }
}
