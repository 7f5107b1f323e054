//! Backlash-mesh jobs over real HTTP: their Monte Carlo (also split into blocks), collocation and adaptive
//! results equal `gearuq run`'s bit for bit, the spec echoes the contact model, the QoIs and the `separated`
//! series see the contact loss, and the linear-only solvers are refused naming the ones that apply.

use std::time::Duration;

use crate::common::{config, run_cli, TestServer};
use serde_json::json;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn backlash_job_over_http_equals_gearuq_run_bit_for_bit() {
    use gearuq::uq::monte_carlo::BLOCK_SAMPLES;
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let model = json!({ "mesh_contact": "backlash" });
    let time = json!({ "mesh_periods": 10, "steps_per_period": 40 });
    let radius =
        json!([ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.04 } } ]);
    // Without quantities a Monte Carlo of two blocks is split over the workers; with them it runs whole.
    let split = json!({
        "name": "backlash, split", "model": model, "time": time, "uncertain": radius,
        "solvers": [
            { "method": "mc", "samples": BLOCK_SAMPLES + 500, "seed": 11 },
            { "method": "collocation", "nodes": 6 },
            { "method": "adaptive", "tolerance": 0.05, "max_runs": 400 }
        ],
        "outputs": ["x1", "dte", "mesh_force", "separated"]
    });
    let whole = json!({
        "name": "backlash, quantities", "model": model, "time": time, "uncertain": radius,
        "solvers": [ { "method": "mc", "samples": 300, "seed": 5 }, { "method": "collocation", "nodes": 6 } ],
        "outputs": ["dte", "mesh_force"],
        "quantities": [ { "output": "contact_loss" }, { "output": "mesh_force", "statistic": "min" } ]
    });
    for spec in [split, whole] {
        let r = server.submit(&spec).await;
        assert_eq!(r.status(), 202);
        let job: serde_json::Value = r.json().await.unwrap();
        assert_eq!(job["spec"]["model"], json!({ "mesh_contact": "backlash", "backlash": 1e-4 }));
        let id = job["id"].as_str().unwrap().to_string();
        let done = server.wait_for(&id, &["succeeded", "failed"], Duration::from_secs(300)).await;
        assert_eq!(done["status"], "succeeded", "{done}");
        let (_, result) = server.get_json(&format!("/v1/jobs/{id}/result")).await;
        let cli = run_cli(&spec, dir.path());
        let (http, local) = (result["solvers"].as_array().unwrap(), cli["solvers"].as_array().unwrap());
        assert_eq!(http.len(), spec["solvers"].as_array().unwrap().len());
        for (a, b) in http.iter().zip(local) {
            // serde_json writes the shortest text that reads back as the same f64: equal text is equal bits.
            assert_eq!(a["series"], b["series"], "solver {}", a["label"]);
            assert_eq!(a["quantities"], b["quantities"], "solver {}", a["label"]);
        }
        if spec["outputs"].as_array().unwrap().contains(&json!("separated")) {
            // A probability per step, above 0 somewhere (the teeth part), for every solver and in the CSV.
            for a in http {
                let p: Vec<f64> = serde_json::from_value(a["series"]["separated"]["mean"].clone()).unwrap();
                assert!(p.iter().all(|x| (0.0..=1.0).contains(x)), "solver {}", a["label"]);
                assert!(p.iter().any(|&x| x > 0.0), "solver {}: the teeth never part", a["label"]);
            }
            let r = reqwest::Client::new().get(server.url(&format!("/v1/jobs/{id}/result.csv"))).send().await.unwrap();
            assert_eq!(r.status(), 200);
            let csv = r.text().await.unwrap();
            let header = csv.lines().next().unwrap();
            assert!(header.contains(".separated.mean") && header.contains(".separated.std"), "{header}");
        }
        if spec["quantities"].is_array() {
            // The teeth part at this operating point; the backlash mesh then carries no force.
            for a in http {
                let lost = a["quantities"]["contact_loss"]["mean"].as_f64().unwrap();
                assert!(lost > 0.0, "solver {}: contact_loss {lost}", a["label"]);
            }
            let least = http[0]["quantities"]["min(mesh_force)"]["quantiles"]["0.01"].as_f64().unwrap();
            assert_eq!(least, 0.0, "the least mesh force of the samples");
        }
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn linear_only_solvers_on_a_backlash_model_are_refused_naming_the_ones_that_apply() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let spec = json!({
        "model": { "mesh_contact": "backlash", "backlash": 5e-5 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } } ],
        "solvers": [ { "method": "mc", "samples": 10 }, { "method": "stability" }, { "method": "pc", "order": 2 } ]
    });
    let r = server.submit(&spec).await;
    assert_eq!(r.status(), 422);
    let body: serde_json::Value = r.json().await.unwrap();
    let errors = body["errors"].as_array().unwrap();
    let paths: Vec<&str> = errors.iter().map(|e| e["path"].as_str().unwrap()).collect();
    assert_eq!(paths, ["solvers[1].method", "solvers[2].method"], "{body}");
    for e in errors {
        assert!(e["message"].as_str().unwrap().contains("mc, collocation or adaptive"), "{e}");
    }
    server.stop().await;
}
