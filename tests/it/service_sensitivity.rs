//! Sobol indices through the service and `gearuq run`: each solver entry's `sensitivity` holds the indices of
//! every output (coordinates, `dte`, `mesh_force`) and every quantity, the same bits by HTTP as in process; the
//! normalised spec states Monte Carlo's runs exactly; sensitivity with a correlation is refused.

use std::time::Duration;

use serde_json::{json, Value};

use crate::common::{config, run_cli, TestServer};

fn spec() -> Value {
    json!({
        "name": "indices of everything",
        "time": { "mesh_periods": 5, "steps_per_period": 60 },
        "uncertain": [
            { "parameter": "wheel_radius", "distribution": { "kind": "beta", "alpha": 2, "beta": 2, "low": 0.98, "high": 1.02 } },
            { "parameter": "mesh_stiffness_mean", "distribution": { "kind": "lognormal", "mean": 2e8, "std": 4e6 } }
        ],
        "sensitivity": true,
        "outputs": ["x1", "dte", "mesh_force"],
        "quantities": [
            { "output": "dte", "statistic": "rms" },
            { "output": "dynamic_factor" },
            { "output": "contact_loss" }
        ],
        "solvers": [
            { "method": "pc", "order": 4 },
            { "method": "collocation", "nodes": 6 },
            { "method": "mc", "samples": 200, "seed": 3 },
            { "method": "adaptive", "tolerance": 0.05 }
        ]
    })
}

/// The `[low, high]` pairs of a Monte Carlo interval list, checked to hold `estimates`.
fn check_intervals(intervals: &Value, estimates: &Value, what: &str) {
    let (intervals, estimates) = (intervals.as_array().unwrap(), estimates.as_array().unwrap());
    assert_eq!(intervals.len(), estimates.len(), "{what}");
    for (ci, x) in intervals.iter().zip(estimates) {
        let (lo, hi, x) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap(), x.as_f64().unwrap());
        assert!(lo <= x && x <= hi, "{what}: {x} not in [{lo}, {hi}]");
    }
}

/// The shape of one solver entry's `sensitivity`: every output and quantity by name, two indices each, and the
/// intervals where the method has them.
fn check_shape(entry: &Value, intervals: bool) {
    let label = entry["label"].as_str().unwrap();
    let s = &entry["sensitivity"];
    assert_eq!(s["parameters"], json!(["wheel_radius", "mesh_stiffness_mean"]), "{label}");
    // (serde_json's map here sorts its keys: the order is the in-process test's, `uq_sensitivity`.)
    let names = |v: &Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&s["outputs"]), ["dte", "mesh_force", "x1"], "{label}");
    assert_eq!(names(&s["quantities"]), ["contact_loss", "dynamic_factor", "rms(dte)"], "{label}");
    for group in ["outputs", "quantities"] {
        for (name, idx) in s[group].as_object().unwrap() {
            let what = format!("{label} {group}.{name}");
            for kind in ["first_order", "total"] {
                let values = idx[kind].as_array().unwrap();
                assert_eq!(values.len(), 2, "{what}: {idx}");
                assert!(values.iter().all(|x| x.as_f64().unwrap().is_finite()), "{what}: {idx}");
                if intervals {
                    check_intervals(&idx[format!("{kind}_ci95")], &idx[kind], &what);
                } else {
                    assert!(idx.get(format!("{kind}_ci95")).is_none(), "{what}: {idx}");
                }
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_with_sensitivity_gives_indices_of_every_output_and_quantity_by_http_and_cli() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let spec = spec();
    let id = server.submit_ok(&spec).await;
    let job = server.wait_for(&id, &["succeeded", "failed"], Duration::from_secs(300)).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    // Pick-freeze costs N (d + 2) runs, and the normalised spec says so exactly.
    assert_eq!(job["spec"]["solvers"][2]["sensitivity_runs"], 800, "{}", job["spec"]);
    let (status, result) = server.get_json(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(status, 200, "{result}");
    let solvers = result["solvers"].as_array().unwrap();
    assert_eq!(solvers[2]["runs"], 800, "{}", solvers[2]["runs"]);
    assert_eq!(solvers[2]["quantities"]["rms(dte)"]["draws"], 400, "the QoIs come from A and B");
    check_shape(&solvers[0], false);
    check_shape(&solvers[1], false);
    check_shape(&solvers[2], true);
    assert!(solvers[3].get("sensitivity").is_none(), "{}", solvers[3]);
    let warnings = solvers[3]["warnings"].as_array().unwrap();
    assert!(warnings.iter().any(|w| w.as_str().unwrap().contains("no Sobol indices")), "{warnings:?}");

    // `gearuq run` gives the same indices, bit for bit (equal shortest-round-trip text is equal bits).
    let cli = run_cli(&spec, dir.path());
    for (a, b) in solvers.iter().zip(cli["solvers"].as_array().unwrap()) {
        assert_eq!(a["sensitivity"], b["sensitivity"], "solver {}", a["label"]);
        assert_eq!(a["quantities"], b["quantities"], "solver {}", a["label"]);
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sensitivity_with_a_correlation_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(config(&dir.path().join("jobs.db"))).await;
    let mut spec = spec();
    spec["correlation"] = json!([[1.0, 0.3], [0.3, 1.0]]);
    let r = server.submit(&spec).await;
    assert_eq!(r.status(), 422);
    let body: Value = r.json().await.unwrap();
    let errors = body["errors"].as_array().unwrap();
    let named = errors.iter().find(|e| e["path"] == "sensitivity").unwrap_or_else(|| panic!("{body}"));
    assert!(named["message"].as_str().unwrap().contains("independent"), "{body}");
    server.stop().await;
}
