//! The UM-Bridge server under `/umbridge`: the protocol's shapes on every route, an evaluation equal bit for
//! bit to `gearuq run` of the same deterministic case, gear quantities that keep their defining relations, and
//! bad input answered in UM-Bridge's error format naming the field.

use serde_json::{json, Value};

use crate::common::{config, run_cli, TestServer};

/// POSTs `body` (raw bytes) to `/umbridge/ROUTE`; the status and the JSON answer.
async fn post_raw(server: &TestServer, route: &str, body: Vec<u8>) -> (u16, Value) {
    let r = server
        .client
        .post(server.url(&format!("/umbridge/{route}")))
        .header("content-type", "application/json")
        .body(body)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    let content_type = r.headers().get("content-type").map(|v| v.to_str().unwrap().to_string());
    assert_eq!(content_type.as_deref(), Some("application/json"), "{route}");
    (status, r.json().await.unwrap())
}

async fn post(server: &TestServer, route: &str, body: &Value) -> (u16, Value) {
    post_raw(server, route, serde_json::to_vec(body).unwrap()).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_route_answers_the_protocols_shape() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;

    let (status, info) = server.get_json("/umbridge/Info").await;
    assert_eq!((status, info), (200, json!({"protocolVersion": 1.0, "models": ["gear"]})));
    let (status, model) = post(&server, "ModelInfo", &json!({"name": "gear"})).await;
    let support = json!({"Evaluate": true, "Gradient": false, "ApplyJacobian": false, "ApplyHessian": false});
    assert_eq!((status, model), (200, json!({ "support": support })));

    // Defaults: one input (wheel_radius), one output (rms(dte), a QoI: length 1).
    assert_eq!(
        post(&server, "InputSizes", &json!({"name": "gear", "config": {}})).await,
        (200, json!({"inputSizes": [1]}))
    );
    assert_eq!(post(&server, "OutputSizes", &json!({"name": "gear"})).await, (200, json!({"outputSizes": [1]})));
    let config = json!({
        "parameters": ["wheel_radius", "mesh_stiffness_mean", "motor_torque"],
        "outputs": ["x1", "rms(dte)", "mesh_force", "dynamic_factor", "max_abs(theta12)"],
        "time": {"mesh_periods": 3, "steps_per_period": 10},
    });
    let body = json!({"name": "gear", "config": config});
    assert_eq!(post(&server, "InputSizes", &body).await, (200, json!({"inputSizes": [3]})));
    assert_eq!(post(&server, "OutputSizes", &body).await, (200, json!({"outputSizes": [31, 1, 31, 1, 1]})));

    // Only Evaluate is supported; the other three routes say so in the protocol's words.
    for route in ["Gradient", "ApplyJacobian", "ApplyHessian"] {
        let (status, answer) = post(&server, route, &json!({"name": "gear"})).await;
        assert_eq!(status, 400, "{route}");
        assert_eq!(answer["error"]["type"], "UnsupportedFeature", "{route}");
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_evaluation_is_gearuq_run_of_the_same_deterministic_case_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let (wheel_radius, mesh_stiffness) = (1.07, 2.1e8);
    let time = json!({"mesh_periods": 4, "steps_per_period": 16});
    let body = json!({
        "name": "gear",
        "input": [[wheel_radius, mesh_stiffness]],
        "config": {
            "parameters": ["wheel_radius", "mesh_stiffness_mean"],
            // Not in the order of Q, and with a QoI in between: the answer keeps the order asked.
            "outputs": ["theta12", "rms(dte)", "x1"],
            "model": {"motor_torque": 180.0},
            "time": time,
        },
    });
    let (status, answer) = post(&server, "Evaluate", &body).await;
    assert_eq!(status, 200, "{answer}");
    let output = answer["output"].as_array().unwrap();
    assert_eq!(output.len(), 3);

    // The same case as a job: each parameter normal about its value; one collocation node is its mean.
    let normal = |mean: f64, std: f64| json!({"kind": "normal", "mean": mean, "std": std});
    let spec = json!({
        "model": {"motor_torque": 180.0},
        "time": time,
        "uncertain": [
            {"parameter": "wheel_radius", "distribution": normal(wheel_radius, 0.01)},
            {"parameter": "mesh_stiffness_mean", "distribution": normal(mesh_stiffness, 1e6)},
        ],
        "solvers": [{"method": "collocation", "nodes": 1}],
        "outputs": ["x1", "theta12"],
    });
    let cli = run_cli(&spec, dir.path());
    let series = &cli["solvers"][0]["series"];
    assert_eq!(output[0], series["theta12"]["mean"]);
    assert_eq!(output[2], series["x1"]["mean"]);
    let bits =
        |v: &Value| -> Vec<u64> { v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap().to_bits()).collect() };
    assert_eq!(bits(&output[2]), bits(&series["x1"]["mean"]));
    assert_eq!(output[2].as_array().unwrap().len(), 4 * 16 + 1);
    // The one run's std is zero: the evaluation is deterministic.
    assert!(series["x1"]["std"].as_array().unwrap().iter().all(|s| s.as_f64() == Some(0.0)));
    let rms = output[1].as_array().unwrap();
    assert_eq!(rms.len(), 1);
    assert!(rms[0].as_f64().unwrap() > 0.0);

    // Evaluating again gives the same bits.
    assert_eq!(post(&server, "Evaluate", &body).await, (200, answer));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gear_quantities_keep_their_defining_relations() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let (_, preset) = server.get_json("/v1/presets/guerine2015").await;
    let value = |name: &str| preset["model"][name].as_f64().unwrap();
    let (mesh_periods, spp) = (10usize, 20usize);
    let body = json!({
        "name": "gear",
        "input": [[1.0]],
        "config": {
            "outputs": ["mesh_force", "dte", "x1", "rms(x1)", "max_abs(x1)", "dynamic_factor", "max(mesh_force)",
                        "separated", "contact_loss"],
            "time": {"mesh_periods": mesh_periods, "steps_per_period": spp},
        },
    });
    let (status, answer) = post(&server, "Evaluate", &body).await;
    assert_eq!(status, 200, "{answer}");
    let out: Vec<Vec<f64>> = answer["output"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect();
    let (force, dte, x1) = (&out[0], &out[1], &out[2]);
    // At t = 0 the state is Qs with stiffness kmax = 2 kc / eps: the mesh force is 2 Cm / (eps rb12), twice
    // the static 2660.44 N over the contact ratio; the dynamic components are zero.
    let static_force = 2660.44;
    let expected = 2.0 * static_force / value("contact_ratio");
    assert!((force[0] - expected).abs() < 1e-3 * expected, "{} vs {expected}", force[0]);
    assert_eq!((dte[0], x1[0]), (0.0, 0.0));
    // The QoIs over the default window (periods 8 to 10: steps 160 to 200) are those of the series.
    let window = &x1[8 * spp..=mesh_periods * spp];
    let rms = (window.iter().map(|x| x * x).sum::<f64>() / window.len() as f64).sqrt();
    let max_abs = window.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!((out[3][0] - rms).abs() <= 1e-9 * rms, "rms(x1) {} vs {rms}", out[3][0]);
    assert!((out[4][0] - max_abs).abs() <= 1e-9 * max_abs, "max_abs(x1) {} vs {max_abs}", out[4][0]);
    let peak = force[8 * spp..=mesh_periods * spp].iter().fold(f64::NEG_INFINITY, |m, &f| m.max(f));
    assert_eq!(out[6][0], peak, "max(mesh_force) is the window's largest mesh force");
    assert!((out[5][0] - peak / static_force).abs() < 1e-4 * out[5][0], "dynamic_factor {}", out[5][0]);
    // `separated` marks the points where the linear mesh's force (k L^T Q, k > 0) is negative, and
    // contact_loss is its share of the window's points.
    let separated = &out[7];
    assert_eq!(separated.len(), force.len());
    for (j, (&s, &f)) in separated.iter().zip(force).enumerate() {
        assert_eq!(s, if f < 0.0 { 1.0 } else { 0.0 }, "separated at point {j}, mesh force {f}");
    }
    let share = separated[8 * spp..=mesh_periods * spp].iter().sum::<f64>() / window.len() as f64;
    assert_eq!(out[8][0], share, "contact_loss is the share of separated points in the window");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_umbridges_error_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let gear = |input: Value, config: Value| json!({"name": "gear", "input": input, "config": config});
    // (route, body, error type, text the message must contain)
    let cases: Vec<(&str, Vec<u8>, &str, &str)> = vec![
        ("Evaluate", b"{not json".to_vec(), "InvalidInput", "not valid JSON"),
        ("Evaluate", b"[1]".to_vec(), "InvalidInput", "JSON object"),
        // Over --body-limit (256 KiB by default): still UM-Bridge's shape, not a bare 413.
        ("Evaluate", vec![b' '; 300_000], "InvalidInput", "the body could not be read"),
        ("Evaluate", br#"{"input": [[1.0]]}"#.to_vec(), "InvalidInput", "name is required"),
        ("Evaluate", br#"{"name": "beam", "input": [[1.0]]}"#.to_vec(), "ModelNotFound", "\"beam\""),
        ("ModelInfo", br#"{"name": 3}"#.to_vec(), "InvalidInput", "name must be a string"),
        ("Evaluate", br#"{"name": "gear"}"#.to_vec(), "InvalidInput", "input is required"),
        ("Evaluate", gear(json!([1.0]), json!({})).to_string().into(), "InvalidInput", "input[0] must be an array"),
        ("Evaluate", gear(json!([[1.0], [1.0]]), json!({})).to_string().into(), "InvalidInput", "exactly 1 vector"),
        ("Evaluate", gear(json!([[1.0, 2.0]]), json!({})).to_string().into(), "InvalidInput", "input[0] has 2 values"),
        ("Evaluate", gear(json!([[-1.0]]), json!({})).to_string().into(), "InvalidInput", "input[0][0] (wheel_radius)"),
        (
            "Evaluate",
            gear(json!([["a"]]), json!({})).to_string().into(),
            "InvalidInput",
            "input[0][0] (wheel_radius) must be a number",
        ),
        ("Evaluate", gear(json!([[1.0]]), json!([])).to_string().into(), "InvalidInput", "config must be an object"),
        ("Evaluate", gear(json!([[1.0]]), json!({"seed": 1})).to_string().into(), "InvalidInput", "config.seed"),
        (
            "InputSizes",
            gear(json!(null), json!({"parameters": []})).to_string().into(),
            "InvalidInput",
            "config.parameters must name",
        ),
        (
            "InputSizes",
            gear(json!(null), json!({"parameters": ["teeth_pinion"]})).to_string().into(),
            "InvalidInput",
            "config.parameters[0]: teeth_pinion cannot",
        ),
        (
            "InputSizes",
            gear(json!(null), json!({"parameters": ["width", "width"]})).to_string().into(),
            "InvalidInput",
            "config.parameters[1]: width is listed twice",
        ),
        (
            "InputSizes",
            gear(json!(null), json!({"parameters": ["wheel_radius"], "model": {"wheel_radius": 1.1}}))
                .to_string()
                .into(),
            "InvalidInput",
            "config.parameters[0]: wheel_radius is also set in config.model",
        ),
        (
            "OutputSizes",
            gear(json!(null), json!({"outputs": ["x9"]})).to_string().into(),
            "InvalidInput",
            "config.outputs[0]: unknown output \"x9\"",
        ),
        (
            "OutputSizes",
            gear(json!(null), json!({"outputs": ["rms(separated)"]})).to_string().into(),
            "InvalidInput",
            "config.outputs[0]: unknown output \"rms(separated)\"",
        ),
        (
            "OutputSizes",
            gear(json!(null), json!({"outputs": ["median(x1)"]})).to_string().into(),
            "InvalidInput",
            "config.outputs[0]",
        ),
        (
            "OutputSizes",
            gear(json!(null), json!({"outputs": ["x1", "x1"]})).to_string().into(),
            "InvalidInput",
            "config.outputs[1]: x1 is listed twice",
        ),
        (
            "OutputSizes",
            gear(json!(null), json!({"time": {"mesh_periods": 0}})).to_string().into(),
            "InvalidInput",
            "config.time.mesh_periods",
        ),
        (
            "OutputSizes",
            gear(json!(null), json!({"time": {"mesh_periods": 100000, "steps_per_period": 100}})).to_string().into(),
            "InvalidInput",
            "(max_steps)",
        ),
        (
            "Evaluate",
            gear(json!([[1.0]]), json!({"model": {"contact_ratio": 2.5}})).to_string().into(),
            "InvalidInput",
            "config.model.contact_ratio",
        ),
    ];
    for (route, body, kind, text) in cases {
        let shown = String::from_utf8_lossy(&body).into_owned();
        let (status, answer) = post_raw(&server, route, body).await;
        assert_eq!(status, 400, "{route} {shown}: {answer}");
        assert_eq!(answer["error"]["type"], kind, "{route} {shown}: {answer}");
        let message = answer["error"]["message"].as_str().unwrap();
        assert!(message.contains(text), "{route} {shown}: {message:?} lacks {text:?}");
        assert_eq!(answer.as_object().unwrap().len(), 1, "only `error`: {answer}");
    }
    // Still serving.
    assert_eq!(server.get_json("/umbridge/Info").await.0, 200);
    server.stop().await;
}
